"""Axle lateral force under a given longitudinal force: what the 2-DoF
bicycle model and the steady-state analysis need from a tire. Each model
answers ``fy(alpha, fx, fz, mu)`` [N] (opposing the slip angle alpha [rad], ISO
8855) for the axle load fz [N], road friction mu [-] and axle longitudinal
force fx [N], and ``cornering_stiffness(fx, fz, mu)`` = -dFy/dalpha at alpha =
0 [N/rad] with fx held. All vectorized over numpy arrays.

* :class:`LinearAxle`: Fy = -C alpha (no saturation, fx ignored).
* :class:`FrictionCircleAxle`: the pure lateral brush (Fiala) curve with
  stiffness C and limit mu Fz, scaled by eta = sqrt(1 - (fx / mu Fz)^2), so
  its peak is the friction circle's Fy_max = sqrt((mu Fz)^2 - fx^2) and its
  cornering stiffness eta C.
* :class:`TireAxle`: any :class:`~monitor.tires.base.TireModel` under
  combined slip: the slip ratio that gives fx at this alpha is found first
  (``slip_for_fx``, seed fig. 4.9), then Fy = forces(s, alpha)[1]. This is
  "brush with inverse slip", Dugoff, modified Dugoff or Magic Formula.

Stiffnesses are proportional to the load: C(Fz) = C0 Fz / Fz0 (as the tire
factory builds its models).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from monitor.tires.base import TireModel

#: alpha step of the central difference of TireAxle.cornering_stiffness [rad]
ALPHA_STEP_RAD = 1e-7


class AxleLateral(ABC):
    """Lateral axle force under a given longitudinal force (module doc)."""

    @abstractmethod
    def fy(self, alpha: ArrayLike, fx: ArrayLike, fz: ArrayLike, mu: ArrayLike) -> np.ndarray:
        """Lateral axle force [N] at slip angle alpha [rad] with longitudinal force fx [N]."""

    def cornering_stiffness(self, fx: ArrayLike, fz: ArrayLike, mu: ArrayLike) -> np.ndarray:
        """-dFy/dalpha at alpha = 0 with fx held [N/rad] (central difference)."""
        h = ALPHA_STEP_RAD
        return -(self.fy(h, fx, fz, mu) - self.fy(-h, fx, fz, mu)) / (2 * h)

    def holds_fx(self, alpha: ArrayLike, fx: ArrayLike, fz: ArrayLike, mu: ArrayLike) -> np.ndarray:
        """Whether the axle can still carry fx at this slip angle (True for
        models that always do; see TireAxle)."""
        return np.ones(np.broadcast_shapes(np.shape(alpha), np.shape(fx), np.shape(fz), np.shape(mu)), dtype=bool)


def fiala_lateral(alpha: ArrayLike, stiffness: ArrayLike, limit: ArrayLike) -> np.ndarray:
    """Pure lateral brush (Fiala) force [N]: with lam = C |tan alpha| / (3 F_max),
    -sign(alpha) F_max (3 lam - 3 lam^2 + lam^3) for lam < 1, else
    -sign(alpha) F_max (seed eq. 2.9 in pure slip). F_max = 0 gives 0."""
    alpha, stiffness, limit = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (alpha, stiffness, limit)))
    t = np.tan(np.clip(alpha, -np.pi / 2 + 1e-9, np.pi / 2 - 1e-9))
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.where(limit > 0, stiffness * np.abs(t) / (3.0 * limit), np.inf)
    shape = np.where(lam < 1.0, 3 * lam - 3 * lam**2 + lam**3, 1.0)
    return np.where(limit > 0, -np.sign(t) * limit * shape, 0.0)


@dataclass(frozen=True)
class LinearAxle(AxleLateral):
    """Fy = -C alpha with constant C [N/rad] (seed eq. 2.2); fx, fz, mu ignored."""

    stiffness_npr: float

    def fy(self, alpha, fx=0.0, fz=0.0, mu=1.0):
        shape = np.broadcast_shapes(np.shape(alpha), np.shape(fx), np.shape(fz), np.shape(mu))
        return np.broadcast_to(-self.stiffness_npr * np.asarray(alpha, dtype=float), shape).copy()

    def cornering_stiffness(self, fx=0.0, fz=0.0, mu=1.0):
        shape = np.broadcast_shapes(np.shape(fx), np.shape(fz), np.shape(mu))
        return np.full(shape, float(self.stiffness_npr))


@dataclass(frozen=True)
class FrictionCircleAxle(AxleLateral):
    """Fiala curve scaled to the friction circle (module doc): C0 [N/rad] at
    the load fz0 [N], proportional to load."""

    stiffness_npr: float
    nominal_load_n: float

    def utilization_factor(self, fx, fz, mu) -> np.ndarray:
        """eta = sqrt(1 - (fx / (mu Fz))^2), 0 when |fx| >= mu Fz [-]."""
        fx, fz, mu = (np.asarray(a, dtype=float) for a in (fx, fz, mu))
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(mu * fz > 0, fx / (mu * fz), np.inf)
        return np.sqrt(np.clip(1.0 - u * u, 0.0, 1.0))

    def fy(self, alpha, fx, fz, mu):
        fz_ = np.asarray(fz, dtype=float)
        eta = self.utilization_factor(fx, fz, mu)
        c = self.stiffness_npr * fz_ / self.nominal_load_n
        return eta * fiala_lateral(alpha, c, np.asarray(mu, dtype=float) * fz_)

    def cornering_stiffness(self, fx, fz, mu):
        """eta C(Fz) [N/rad] (closed form)."""
        return self.utilization_factor(fx, fz, mu) * self.stiffness_npr * np.asarray(fz, dtype=float) / self.nominal_load_n


@dataclass(frozen=True)
class TireAxle(AxleLateral):
    """A tire model under combined slip with fx imposed through the inverse
    slip (module doc). fx beyond the tire's capacity at that alpha saturates
    at the peak slip (TireModel.slip_for_fx)."""

    tire: TireModel

    def slip(self, alpha, fx, fz, mu) -> np.ndarray:
        """Slip ratio [-] that gives fx at slip angle alpha."""
        return self.tire.slip_for_fx(fx, fz, mu, alpha)

    def fy(self, alpha, fx, fz, mu):
        alpha, fx, fz, mu = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (alpha, fx, fz, mu)))
        s = self.slip(alpha, fx, fz, mu)
        return self.tire.forces(s, alpha, fz, mu)[1]

    def holds_fx(self, alpha, fx, fz, mu, rtol: float = 1e-4):
        """False where fx exceeds what the tire gives at this slip angle (the
        inverse then returns the peak slip: in a real car the wheel would
        lock or spin up)."""
        alpha, fx, fz, mu = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (alpha, fx, fz, mu)))
        got = self.tire.forces(self.slip(alpha, fx, fz, mu), alpha, fz, mu)[0]
        return np.abs(got - fx) <= rtol * np.maximum(np.abs(fx), 1.0)

    def cornering_stiffness(self, fx, fz, mu):
        """-dFy/dalpha at alpha = 0 at the slip that gives fx at alpha = 0
        (Fx(s, alpha) is even in alpha, so holding s or fx is the same to
        first order) [N/rad]."""
        fx, fz, mu = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (fx, fz, mu)))
        s = self.tire.slip_for_fx(fx, fz, mu, 0.0)
        h = ALPHA_STEP_RAD
        return -(self.tire.forces(s, h, fz, mu)[1] - self.tire.forces(s, -h, fz, mu)[1]) / (2 * h)
