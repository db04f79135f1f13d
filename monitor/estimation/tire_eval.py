"""Scalar evaluation of a tire model for the per-cycle path.

A :class:`~monitor.tires.base.TireModel` is vectorized over numpy arrays;
one cycle needs it at a few points, where a numpy call costs tens of
microseconds. The per-cycle code is compiled (numba): :func:`tire_forces`
calls the model's scalar kernel when it is one of the project's kernel
models (selected by a kind code, the kernels called as globals so the
compiled callers stay cacheable), and otherwise returns to Python (numba
object mode) for ``model.forces`` on floats. Same physics either way.
:func:`slip_for_fx_nb` is the observer's warm-started inverse on top of it.
:class:`ScalarTire` holds one model's kind, parameter vector and registry
slot, and offers both from Python.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, objmode

import monitor.tires.brush as _brush
import monitor.tires.dugoff as _dugoff
import monitor.tires.linear as _linear
import monitor.tires.magic_formula_kernel as _mfk
import monitor.tires.slip as _slip
from monitor.numba_cache import drop_stale_cache
from monitor.tires.base import KernelTireModel, TireModel

# the compiled functions below have the tire kernels compiled into them
drop_stale_cache(__file__, [_brush, _dugoff, _linear, _mfk, _slip])

from monitor.tires.brush import brush_forces  # noqa: E402
from monitor.tires.dugoff import dugoff_forces, modified_dugoff_forces  # noqa: E402
from monitor.tires.linear import linear_forces  # noqa: E402
from monitor.tires.magic_formula_kernel import mf_forces  # noqa: E402

#: tire kinds: a Python model (object mode), then the compiled kernels
KIND_PYTHON, KIND_MAGIC_FORMULA, KIND_LINEAR, KIND_BRUSH, KIND_DUGOFF, KIND_MODIFIED_DUGOFF = range(6)

_KIND_OF_KERNEL = {
    id(mf_forces): KIND_MAGIC_FORMULA,
    id(linear_forces): KIND_LINEAR,
    id(brush_forces): KIND_BRUSH,
    id(dugoff_forces): KIND_DUGOFF,
    id(modified_dugoff_forces): KIND_MODIFIED_DUGOFF,
}

#: the models evaluated in object mode, by slot (kept alive for the process)
_PYTHON_MODELS: list = []
_PYTHON_SLOTS: dict[int, int] = {}


def _python_forces(slot, s, alpha, fz, mu):
    """Forces of the registered Python model ``slot`` on floats (called from compiled code)."""
    fx, fy = _PYTHON_MODELS[slot].forces(s, alpha, fz, mu)
    return float(fx), float(fy)


@njit(cache=True)  # no nogil: the object-mode branch takes the GIL (its callers release it)
def tire_forces(kind, slot, s, alpha, fz, mu, p):  # pragma: no cover - compiled
    """(Fx, Fy) [N] of the tire ``kind`` with kernel parameters p (or of
    the Python model registered at ``slot`` for KIND_PYTHON)."""
    if kind == KIND_MAGIC_FORMULA:
        return mf_forces(s, alpha, fz, mu, p)
    if kind == KIND_LINEAR:
        return linear_forces(s, alpha, fz, mu, p)
    if kind == KIND_BRUSH:
        return brush_forces(s, alpha, fz, mu, p)
    if kind == KIND_DUGOFF:
        return dugoff_forces(s, alpha, fz, mu, p)
    if kind == KIND_MODIFIED_DUGOFF:
        return modified_dugoff_forces(s, alpha, fz, mu, p)
    with objmode(fx="float64", fy="float64"):
        fx, fy = _python_forces(slot, s, alpha, fz, mu)
    return fx, fy


@njit(cache=True, nogil=True)
def slip_for_fx_nb(kind, slot, p, fx, fz, mu, alpha, s0, s_max, iterations):  # pragma: no cover - compiled
    """Slip ratio s [-] giving longitudinal force fx [N] at (alpha, fz, mu):
    a few secant-Newton steps from the warm start s0, kept on |s| <= s_max;
    a step that meets a non-positive slope (beyond the peak) stops there
    (see ScalarTire.slip_for_fx)."""
    if not (fx == fx and fz > 0.0 and mu > 0.0):
        return 0.0
    s = max(-s_max, min(s_max, s0 if s0 == s0 else 0.0))
    h = 1e-5
    for _ in range(iterations):
        f0 = tire_forces(kind, slot, s, alpha, fz, mu, p)[0]
        f1 = tire_forces(kind, slot, s + h, alpha, fz, mu, p)[0]
        slope = (f1 - f0) / h
        if not slope > 0.0:
            break
        s_new = max(-s_max, min(s_max, s - (f0 - fx) / slope))
        if abs(s_new - s) < 1e-7:
            s = s_new
            break
        s = s_new
    return s if math.isfinite(s) else 0.0


def tire_kind(model: TireModel) -> int:
    """The kind code of ``model``: its kernel's, or KIND_PYTHON."""
    if isinstance(model, KernelTireModel):
        return _KIND_OF_KERNEL.get(id(type(model).kernel), KIND_PYTHON)
    return KIND_PYTHON


class ScalarTire:
    """``forces(s, alpha, fz, mu) -> (fx, fy)`` on floats [N] for one model."""

    __slots__ = ("model", "kind", "slot", "_params")

    def __init__(self, model: TireModel):
        self.model = model
        self.kind = tire_kind(model)
        if isinstance(model, KernelTireModel) and self.kind != KIND_PYTHON:
            self._params = np.ascontiguousarray(model.kernel_params(), dtype=np.float64)
            self.slot = -1
        else:
            self._params = np.zeros(1, dtype=np.float64)
            slot = _PYTHON_SLOTS.get(id(model))
            if slot is None or _PYTHON_MODELS[slot] is not model:
                slot = len(_PYTHON_MODELS)
                _PYTHON_MODELS.append(model)
                _PYTHON_SLOTS[id(model)] = slot
            self.slot = slot
        self.forces(0.0, 0.0, 1000.0, 1.0)  # warm the compiled dispatch now, not in the first cycle

    @property
    def params(self) -> np.ndarray:
        """The kernel parameter vector (a 1-element placeholder for a Python model)."""
        return self._params

    def forces(self, s: float, alpha: float, fz: float, mu: float) -> tuple[float, float]:
        fx, fy = tire_forces(self.kind, self.slot, float(s), float(alpha), float(fz), float(mu), self._params)
        return float(fx), float(fy)

    def slip_for_fx(self, fx: float, fz: float, mu: float, alpha: float, s0: float = 0.0,
                    s_max: float = 0.3, iterations: int = 3) -> float:
        """Slip ratio s [-] giving longitudinal force fx [N] at (alpha, fz,
        mu): a few secant-Newton steps from the warm start s0 (the previous
        cycle's slip), kept on the pre-peak branch |s| <= s_max; a step that
        meets a non-positive slope (beyond the peak) stops there. Meant for
        the per-cycle observer; the analysis uses the bracketing inverse of
        monitor.tires.inverse."""
        return float(slip_for_fx_nb(self.kind, self.slot, self._params, float(fx), float(fz), float(mu),
                                    float(alpha), float(s0), float(s_max), int(iterations)))
