"""Tire models (seed 2.2).

Modules: ``base`` (TireModel interface, KernelTireModel), ``slip`` (slip
definitions of seed eq. 2.1), ``linear``, ``brush``, ``dugoff`` (Dugoff and
modified Dugoff), ``magic_formula`` + ``magic_formula_kernel`` (PAC2002),
``tir`` (.tir reader), ``inverse`` (Fx -> s), ``factory`` (axle and wheel
models for the configured vehicle), ``config`` (the ``tires`` section).
"""
