"""Real-kernel SocketCAN test harness.

The tests marked ``vcan`` need a Linux kernel with a working ``vcan0``.
:mod:`tests.vcan.environment` decides where they run: directly on a host that
has (or can create) vcan0, or inside a QEMU guest (software emulation only, no
network interface) built from Debian packages by :mod:`tests.vcan.image` and
booted by :mod:`tests.vcan.guest`. :mod:`tests.vcan.pytest_plugin` runs all
selected vcan tests of a pytest session inside one guest boot and reports
their results on the host. :mod:`tests.vcan.canutils` and
:mod:`tests.vcan.daemon` are the helpers the tests use on the bus.

Developer entry point::

    python -m tests.vcan.guest prepare          # fetch kernel, build initramfs (cached)
    python -m tests.vcan.guest run -- candump -L -n 1 vcan0
"""
