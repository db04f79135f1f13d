"""The vehicle simulator: a car that is not the monitor's own model.

Layers, bottom up:

- :mod:`~monitor.sim.plant_kernel` / :mod:`~monitor.sim.plant_twotrack`:
  the two-track plant (numba kernel, 1 kHz internal step), per-wheel PAC2002
  Magic Formula tires of its own (:mod:`~monitor.sim.plant_tires`),
  parameters in :mod:`~monitor.sim.plant_params`;
- :mod:`~monitor.sim.driver` (speed PI, path-following steering),
  :mod:`~monitor.sim.powertrain` (gearbox, engine, brakes),
  :mod:`~monitor.sim.excitation` (request, ramp, gate on the monitor's
  command), :mod:`~monitor.sim.sensors` (noise, bias);
- :mod:`~monitor.sim.vehicle_messages` and :mod:`~monitor.sim.can_output`:
  the default DBC's messages at their rates, encoded with counter and CRC;
- :mod:`~monitor.sim.manoeuvres`: straight ahead, constant radius, step
  steer, with the excitation schedule;
- :mod:`~monitor.sim.loss_of_control` and :mod:`~monitor.sim.truth`: the
  ground truth (loss of control from the true state, truth CSV);
- :mod:`~monitor.sim.car`: :class:`SimulatedCar`, one control period per
  ``step()``; :mod:`~monitor.sim.closed_loop`: lock step with a monitor in
  one process, or on a python-can bus.

Tools on top of the simulator, the runtime and the replay:
:mod:`~monitor.sim.demo` (the simulated car on the daemon's bus for
``stabmon run`` without a car), :mod:`~monitor.sim.bus_bridge` (a bus
participant in its own process), :mod:`~monitor.sim.replay_set` (the recorded
test matrix in ``replay/``), :mod:`~monitor.sim.validation_set` and
:mod:`~monitor.sim.validation` (``stabmon validate``).
"""
