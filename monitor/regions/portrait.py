"""Phase portraits and their classification into stable regions.

A condition is one input set (mu [-], vx [m/s], steering-wheel angle [rad],
excitation torque T [Nm], front bias b_f [-]). The excitation splits T as
the project defines it: front axle +b_f T (propulsion), rear
axle -(1 - b_f) T (brake). Road-wheel angle = steering-wheel angle /
steering ratio. Front-axle spin inertia: two wheels plus the engine inertia
reflected through the gear the driveline picks for the initial speed (the
excitation's propulsion comes through the engaged driveline). Initial
states: side-slip beta0 and yaw rate r0 from the state grid at speed vx,
wheels free rolling; the torques step on at t = 0.

Classification of one trajectory (settings: ClassificationSettings):

* unstable when it leaves the bounds: |beta| > beta_bound, |r| > r_bound,
  rear slip ratio below rear_lock_slip for longer than rear_lock_max_s (the
  integrator's stop rule);
* below the speed floor (the excitation braked the car almost to a stop
  within the horizon): stable when the rear wheel rolls and the yaw rate is
  within r_tol of the kinematic vx tan(delta) / L at that speed (a car
  braked to a stop without spinning is not unstable), else unstable;
* stable when it settles early: within half the tolerances (beta_tol, r_tol,
  rear_slip_tol mu) of the equilibrium at the initial speed with |beta'|,
  |r'| below half their rate tolerances for settle_hold_s, and the rear wheel
  not locked. The rear slip ratio is part of "near": the wheel modes are
  fast, so a trajectory at the equilibrium's (beta, r) has its rear slip
  there too, unless the rear wheel is still sliding towards its force peak
  under a brake torque it cannot carry at the trajectory's slip angle, and
  locks after the body states looked settled;
* otherwise, at the horizon: stable when it ends within beta_tol / r_tol /
  rear_slip_tol mu of the equilibrium *at its final speed* (vx drifts when
  b_f != 0.5; the equilibrium is tabulated at three speeds along the drift
  and interpolated) with |beta'| < beta_rate_tol and |r'| < r_rate_tol and
  the rear wheel not locked (slip ratio above rear_lock_slip).

Empty region, without simulating: when no frozen-speed equilibrium exists, or
it is unstable (an eigenvalue in the right half plane), or it violates the
bounds itself (rear wheel locked, |beta| or |r| beyond the bounds)
(:mod:`monitor.regions.equilibrium`).

The region of a condition is classified coarse-to-fine
(:mod:`monitor.regions.refine`, first stride BuilderSettings.coarse_stride),
with the requests of all conditions of a batch integrated in one call of the
compiled batch integrator (:func:`monitor.vehicle.integrate.simulate_batch`);
trajectories are independent, so a condition's result does not depend on the
batch it is in. At delta_sw = 0 the region is made exactly point-symmetric by
intersecting it with its reflection (conservative; differences are at the
level of integration round-off).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from monitor.regions.config import TableConfig
from monitor.regions.equilibrium import Equilibria, find_equilibria
from monitor.regions.refine import RegionRefinement
from monitor.regions.table import STATE_SCALINGS, STATUS_NO_STABLE_EQUILIBRIUM, STATUS_SIMULATED, state_scale
from monitor.vehicle import equations as eq
from monitor.vehicle.excitation import excitation_axle_torques
from monitor.vehicle.fivedof import FiveDofInputs, FiveDofModel
from monitor.vehicle.integrate import BatchResult, Status, StopRule, simulate_batch

#: settle test guard on the wheel-slip acceleration |w' Re - vx'| [m/s^2]: only
#: excludes the first wheel transient after the torque step (the body states decide)
SETTLE_WHEEL_MPS2 = 3.0


def excitation_inputs(rows: np.ndarray, steering_ratio: float, front_inertia_kgm2=None) -> FiveDofInputs:
    """Model inputs for condition rows (n, 5) = (mu, vx, steer_wheel, T, b_f):
    delta = steer / ratio, Tf = +b_f T, Tr = -(1 - b_f) T;
    front_inertia_kgm2 per row (None: the model's)."""
    rows = np.atleast_2d(rows)
    mu, _, steer, torque, bias = rows.T
    tf, tr = excitation_axle_torques(torque, bias)
    return FiveDofInputs(steer / steering_ratio, tf, tr, mu, front_inertia_kgm2)


def front_inertia_for_speeds(vehicle, driveline, vx_mps: np.ndarray) -> np.ndarray:
    """Front-axle spin inertia [kg m^2] per speed: two wheels plus the engine
    inertia reflected through the gear the driveline picks for that speed
    (monitor.vehicle.driveline.front_axle_inertia_for_speed); wheels only
    without a driveline."""
    vx = np.asarray(vx_mps, float)
    if driveline is None:
        return np.full(vx.shape, 2.0 * vehicle.wheel_inertia_kgm2)
    from monitor.vehicle.driveline import front_axle_inertia_for_speed

    speeds, inverse = np.unique(vx, return_inverse=True)
    values = np.array([front_axle_inertia_for_speed(vehicle, driveline, float(v))[1] for v in speeds])
    return values[inverse.reshape(vx.shape)]


@dataclass
class ConditionBatch:
    """Results for n conditions: masks (n, n_beta, n_r) bool, status (n,)
    int8 (table STATUS_*), equilibrium (n, 2) [rad, rad/s] (NaN when none),
    n_simulated (n,) trajectories integrated."""

    masks: np.ndarray
    status: np.ndarray
    equilibrium: np.ndarray
    n_simulated: np.ndarray


@dataclass(frozen=True)
class ConditionEquilibria:
    """Per condition row: its frozen-speed equilibria ``e0``, whether each is
    an acceptable stable one (``ok``), and for those the equilibria along the
    speed drift over the horizon (``speeds``, ``beta_tab`` [rad], ``r_tab``
    [rad/s], ``slip_tab`` [-] the rear slip ratio, (n, 3), NaN for the others) (ConditionSolver.condition_equilibria).
    Every row's values depend on that row only, so they may be found for many
    conditions in one batch and handed to the solve of each."""

    e0: Equilibria
    ok: np.ndarray
    speeds: np.ndarray
    beta_tab: np.ndarray
    r_tab: np.ndarray
    slip_tab: np.ndarray

    def take(self, idx: np.ndarray) -> ConditionEquilibria:
        return ConditionEquilibria(_take(self.e0, idx), self.ok[idx], self.speeds[idx], self.beta_tab[idx],
                                   self.r_tab[idx], self.slip_tab[idx])

    @classmethod
    def concatenate(cls, parts: list[ConditionEquilibria]) -> ConditionEquilibria:
        """The rows of ``parts`` one after another."""
        e0 = Equilibria(*(np.concatenate([getattr(p.e0, f.name) for p in parts])
                          for f in dataclasses.fields(Equilibria)))
        return cls(e0, *(np.concatenate([getattr(p, name) for p in parts])
                         for name in ("ok", "speeds", "beta_tab", "r_tab", "slip_tab")))


class ConditionSolver:
    """Classifies initial-state grids of conditions (module docstring)."""

    def __init__(self, model: FiveDofModel, table: TableConfig, driveline=None, backend: str = "auto"):
        self.model = model
        self.driveline = driveline
        self.table = table
        self.cls = table.classification
        self.dt = table.builder.dt_s
        self.n_steps = int(round(self.cls.horizon_s / self.dt))
        self.stride = table.builder.coarse_stride
        self.backend = backend
        beta, r = table.grid.state_axes_si()
        self.beta_nodes = beta  # the stored state grid (state_nodes: a condition's own)
        self.r_nodes = r
        self.state_exponents = STATE_SCALINGS[table.grid.state_scaling]
        self.state_v_ref = table.grid.state_reference_speed_kmh / 3.6
        self.state_v_floor = table.grid.state_speed_floor_kmh / 3.6
        c = self.cls
        self.beta_tol = math.radians(c.beta_tol_deg)
        self.r_tol = math.radians(c.r_tol_degps)
        self.beta_rate_tol = math.radians(c.beta_rate_tol_degps)
        self.r_rate_tol = math.radians(c.r_rate_tol_degps2)
        self.slip_tol = c.rear_slip_tol
        self.stop_rule = StopRule(
            beta_max_rad=math.radians(c.beta_bound_deg),
            r_max_radps=c.r_bound_radps,
            vx_min_mps=c.speed_floor_kmh / 3.6,
            lock_slip=c.rear_lock_slip,
            rear_lock_max_s=c.rear_lock_max_s,
            settle=True,
            settle_beta_rate_radps=0.5 * self.beta_rate_tol,
            settle_r_rate_radps2=0.5 * self.r_rate_tol,
            settle_wheel_mps2=SETTLE_WHEEL_MPS2,
            settle_hold_s=c.settle_hold_s,
            settle_beta_tol_rad=0.5 * self.beta_tol,
            settle_r_tol_radps=0.5 * self.r_tol,
            settle_rear_slip_tol=0.5 * self.slip_tol,
        )

    @classmethod
    def from_context(cls, ctx) -> ConditionSolver:
        """Model from a BuildContext: axle tire models of the configured type."""
        from monitor.tires.factory import axle_tire_models

        front, rear = axle_tire_models(ctx.tires, ctx.vehicle, config_dir=ctx.config_dir)
        return cls(FiveDofModel(ctx.vehicle, front, rear), ctx.table, driveline=ctx.driveline)

    def state_scale(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per condition row, the factors (k_beta, k_r) from the stored state
        grid to the row's own (monitor.regions.table.state_scale)."""
        rows = np.atleast_2d(np.asarray(rows, float))
        a, p = self.state_exponents
        kb, kr = state_scale(a, p, self.state_v_ref, self.state_v_floor, rows[:, 0].copy(), rows[:, 1].copy())
        return np.asarray(kb, float), np.asarray(kr, float)

    def state_nodes(self, row) -> tuple[np.ndarray, np.ndarray]:
        """The initial-state grid (beta [rad], r [rad/s]) of one condition."""
        kb, kr = self.state_scale(np.asarray(row, float).reshape(1, -1))
        return self.beta_nodes * float(kb[0]), self.r_nodes * float(kr[0])

    def inputs(self, rows: np.ndarray) -> FiveDofInputs:
        """Model inputs of condition rows (excitation torques, road-wheel
        angle, mu, front-axle inertia for the initial speed)."""
        rows = np.atleast_2d(rows)
        jf = front_inertia_for_speeds(self.model.vehicle, self.driveline, rows[:, 1])
        return excitation_inputs(rows, self.model.vehicle.steering_ratio, jf)

    # ------------------------------------------------------------ equilibria
    def equilibria(self, rows: np.ndarray) -> tuple[Equilibria, np.ndarray]:
        """Frozen-speed equilibria of the rows and whether each is an
        acceptable stable equilibrium (stable and inside the bounds)."""
        rows = np.atleast_2d(rows)
        e = find_equilibria(self.model, rows[:, 1], self.inputs(rows))
        ok = (
            e.stable
            & (np.abs(e.beta_rad) < self.stop_rule.beta_max_rad)
            & (np.abs(e.r_radps) < self.stop_rule.r_max_radps)
            & (e.slip_rear > self.cls.rear_lock_slip)
        )
        return e, ok

    def _drift_tables(self, rows: np.ndarray, e0: Equilibria) -> tuple[np.ndarray, ...]:
        """Equilibria at vx0, vx0 + vx' H/2, vx0 + vx' H (H the horizon, vx'
        = ax + r vy the body-frame rate of vx at the equilibrium: in a turn the
        yaw rate turns the lateral velocity into forward speed, which outweighs
        a small net braking force at low speed): speeds (n, 3) increasing,
        beta_eq, r_eq and the rear slip ratio (n, 3); NaN where none."""
        n = rows.shape[0]
        vx_rate = e0.ax_mps2 + e0.r_radps * e0.state[:, 1]
        drift = np.nan_to_num(vx_rate) * self.cls.horizon_s
        speeds = rows[:, 1:2] + drift[:, None] * np.array([0.0, 0.5, 1.0])[None, :]
        rep = np.repeat(rows, 3, axis=0)
        rep[:, 1] = speeds.reshape(-1)
        e, ok = self.equilibria(rep)
        beta = np.where(ok, e.beta_rad, np.nan).reshape(n, 3)
        r = np.where(ok, e.r_radps, np.nan).reshape(n, 3)
        slip = np.where(ok, e.slip_rear, np.nan).reshape(n, 3)
        order = np.argsort(speeds, axis=1)
        take = np.take_along_axis
        return take(speeds, order, 1), take(beta, order, 1), take(r, order, 1), take(slip, order, 1)

    def condition_equilibria(self, rows: np.ndarray) -> ConditionEquilibria:
        """The equilibria a solve of the condition rows needs (ConditionEquilibria):
        Newton's method runs vectorized over the rows, so one call for many
        conditions costs far less than one per few (the numpy work per call
        dominates small batches)."""
        rows = np.atleast_2d(np.asarray(rows, float))
        n = rows.shape[0]
        e0, ok = self.equilibria(rows)
        speeds, beta_tab, r_tab, slip_tab = (np.full((n, 3), np.nan) for _ in range(4))
        live = np.flatnonzero(ok)
        if live.size:
            speeds[live], beta_tab[live], r_tab[live], slip_tab[live] = self._drift_tables(rows[live], _take(e0, live))
        return ConditionEquilibria(e0, ok, speeds, beta_tab, r_tab, slip_tab)

    # -------------------------------------------------------------- simulate
    def simulate(self, rows: np.ndarray, beta0: np.ndarray, r0: np.ndarray, targets, record_every: int = 0,
                 stop: StopRule | None = None) -> BatchResult:
        """Integrate trajectories: row k of ``rows`` (conditions, one per
        trajectory) from (beta0[k], r0[k]) with free-rolling wheels; stop rule
        of the classification unless ``stop`` is given."""
        m = self.model
        delta = rows[:, 2] / m.vehicle.steering_ratio
        x0 = m.free_rolling_state(rows[:, 1], beta0, r0, delta)
        return simulate_batch(m, x0, self.inputs(rows), dt=self.dt,
                              n_steps=self.n_steps, stop=stop or self.stop_rule, targets=targets,
                              record_every=record_every, backend=self.backend)

    def classify(self, res: BatchResult, rows: np.ndarray, speeds: np.ndarray, beta_tab: np.ndarray,
                 r_tab: np.ndarray, slip_tab: np.ndarray) -> np.ndarray:
        """Stable flags of simulated trajectories (module docstring).
        speeds / beta_tab / r_tab / slip_tab: per trajectory (n, 3) equilibrium tables."""
        x = res.x_final
        s_r = eq.slip_ratio_and_rate(x[:, 4] * self.model.vehicle.wheel_radius_m, x[:, 0],
                                     self.model.standstill_speed_mps)[0]
        rolling = s_r > self.cls.rear_lock_slip  # a locked rear wheel never counts as settled
        stable = (res.status == Status.SETTLED) & rolling
        slow = np.flatnonzero((res.status == Status.SLOW) & rolling)
        if slow.size:  # braked to the speed floor: stable when it turns only as the wheels roll
            delta = rows[slow, 2] / self.model.vehicle.steering_ratio
            r_kin = x[slow, 0] * np.tan(delta) / self.model.vehicle.wheelbase_m
            stable[slow] = np.abs(x[slow, 2] - r_kin) < self.r_tol
        open_ = np.flatnonzero((res.status == Status.HORIZON) & rolling)
        if open_.size:
            x = res.x_final[open_]
            ev = self.model.evaluate_consistent(x, self.inputs(rows[open_]))
            beta = np.arctan2(x[:, 1], x[:, 0])
            beta_dot = eq.side_slip_rate(x[:, 0], x[:, 1], ev.xdot[:, 0], ev.xdot[:, 1])
            r_dot = ev.xdot[:, 2]
            b_eq = _interp_rows(x[:, 0], speeds[open_], beta_tab[open_])
            r_eq = _interp_rows(x[:, 0], speeds[open_], r_tab[open_])
            s_eq = _interp_rows(x[:, 0], speeds[open_], slip_tab[open_])
            near = ((np.abs(beta - b_eq) < self.beta_tol) & (np.abs(x[:, 2] - r_eq) < self.r_tol)
                    & (np.abs(s_r[open_] - s_eq) < self.slip_tol * rows[open_, 0]))
            calm = (np.abs(beta_dot) < self.beta_rate_tol) & (np.abs(r_dot) < self.r_rate_tol)
            stable[open_] = near & calm
        return stable

    def classify_states(self, rows: np.ndarray, beta0: np.ndarray, r0: np.ndarray) -> np.ndarray:
        """Stable flags of single trajectories at exact inputs, classified
        exactly as the builder classifies grid nodes: row k of ``rows`` (n, 5)
        (mu, vx [m/s], steering-wheel angle [rad, any sign], T [Nm], b_f)
        started from (beta0[k] [rad], r0[k] [rad/s]) with free-rolling wheels.
        A row without an acceptable stable equilibrium is unstable without
        simulating. Vectorized over the batch (one integrator call)."""
        rows = np.atleast_2d(np.asarray(rows, float))
        beta0 = np.asarray(beta0, float).reshape(-1)
        r0 = np.asarray(r0, float).reshape(-1)
        stable = np.zeros(rows.shape[0], bool)
        eq = self.condition_equilibria(rows)
        live = np.flatnonzero(eq.ok)
        if live.size == 0:
            return stable
        sub = rows[live]
        sub_eq = eq.take(live)
        res = self.simulate(sub, beta0[live], r0[live], (sub_eq.e0.beta_rad, sub_eq.e0.r_radps, sub_eq.e0.slip_rear))
        stable[live] = self.classify(res, sub, sub_eq.speeds, sub_eq.beta_tab, sub_eq.r_tab, sub_eq.slip_tab)
        return stable

    # ----------------------------------------------------------------- solve
    def solve(self, rows: np.ndarray, stride: int | None = None,
              equilibria: ConditionEquilibria | None = None) -> ConditionBatch:
        """Regions of the conditions ``rows`` (n, 5) (module docstring);
        ``equilibria``: their condition_equilibria, when found beforehand
        (the builder finds them for many work units at once).

        Work saved without changing any result: conditions with T = 0 differ
        only in b_f, which then has no effect, so they are solved once; at
        delta_sw = 0 each initial state and its point reflection share one
        simulation."""
        rows = np.atleast_2d(np.asarray(rows, float))
        key = rows.copy()
        key[key[:, 3] == 0.0, 4] = 0.5
        uniq, index, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
        # (a T = 0 row's equilibria are its key row's: both axle torques are zero whatever b_f)
        res = self._solve_unique(uniq, stride or self.stride, equilibria.take(index) if equilibria is not None else None)
        inverse = inverse.reshape(-1)
        first = np.zeros(rows.shape[0], bool)  # the work is counted once, at the first duplicate
        first[np.unique(inverse, return_index=True)[1]] = True
        return ConditionBatch(res.masks[inverse], res.status[inverse], res.equilibrium[inverse],
                              np.where(first, res.n_simulated[inverse], 0).astype(np.int32))

    def _solve_unique(self, rows: np.ndarray, stride: int, eq: ConditionEquilibria | None = None) -> ConditionBatch:
        n = rows.shape[0]
        nb, nr = self.beta_nodes.size, self.r_nodes.size
        masks = np.zeros((n, nb, nr), bool)
        status = np.full(n, STATUS_NO_STABLE_EQUILIBRIUM, np.int8)
        equilibrium = np.full((n, 2), np.nan)
        n_sim = np.zeros(n, np.int32)
        if eq is None:
            eq = self.condition_equilibria(rows)
        live = np.flatnonzero(eq.ok)
        if live.size == 0:
            return ConditionBatch(masks, status, equilibrium, n_sim)
        status[live] = STATUS_SIMULATED
        equilibrium[live, 0] = eq.e0.beta_rad[live]
        equilibrium[live, 1] = eq.e0.r_radps[live]
        sub = rows[live]
        sub_eq = eq.take(live)
        sub_e = sub_eq.e0
        speeds, beta_tab, r_tab, slip_tab = sub_eq.speeds, sub_eq.beta_tab, sub_eq.r_tab, sub_eq.slip_tab
        scale_b, scale_r = self.state_scale(sub)
        refs = [RegionRefinement((nb, nr), stride, seeds=self._seeds(sub_e.beta_rad[k] / scale_b[k],
                                                                     sub_e.r_radps[k] / scale_r[k]))
                for k in range(live.size)]
        symmetric = sub[:, 2] == 0.0
        cache = np.full((live.size, nb, nr), -1, np.int8)  # labels by (condition, node); -1 unknown
        while True:
            req_k, req_b, req_r = [], [], []
            for k, ref in enumerate(refs):
                if not ref.done:
                    bi, ri = ref.pending()
                    if symmetric[k]:  # simulate the canonical one of each mirror pair
                        mirror = (nb - 1 - bi) * nr + (nr - 1 - ri) < bi * nr + ri
                        bi = np.where(mirror, nb - 1 - bi, bi)
                        ri = np.where(mirror, nr - 1 - ri, ri)
                    req_k.append(np.full(bi.size, k))
                    req_b.append(bi)
                    req_r.append(ri)
            if not req_k:
                break
            own = np.concatenate(req_k)
            bi = np.concatenate(req_b)
            ri = np.concatenate(req_r)
            todo = cache[own, bi, ri] < 0
            flat = np.unique((own * nb + bi) * nr + ri)  # sorted, deduplicated requests
            flat = flat[cache.reshape(-1)[flat] < 0]
            if todo.any() and flat.size:
                own_s, rem = np.divmod(flat, nb * nr)
                bi_s, ri_s = np.divmod(rem, nr)
                trows = sub[own_s]
                result = self.simulate(trows, self.beta_nodes[bi_s] * scale_b[own_s], self.r_nodes[ri_s] * scale_r[own_s],
                                       (sub_e.beta_rad[own_s], sub_e.r_radps[own_s], sub_e.slip_rear[own_s]))
                stable = self.classify(result, trows, speeds[own_s], beta_tab[own_s], r_tab[own_s], slip_tab[own_s])
                cache.reshape(-1)[flat] = stable.astype(np.int8)
                np.add.at(n_sim, live[own_s], 1)
            for k, ref in enumerate(refs):
                if ref.done:
                    continue
                bi, ri = ref.pending()
                labels = cache[k, bi, ri]
                if symmetric[k]:
                    labels = np.maximum(labels, cache[k, nb - 1 - bi, nr - 1 - ri])
                ref.receive(labels == 1)
        for k, ref in enumerate(refs):
            m = ref.result()
            if symmetric[k]:
                m = m & m[::-1, ::-1]
            masks[live[k]] = m
        return ConditionBatch(masks, status, equilibrium, n_sim)

    def _seeds(self, beta_eq: float, r_eq: float) -> tuple[np.ndarray, np.ndarray]:
        """Node indices of the state cell holding the equilibrium (in the
        stored grid's coordinates), so a region smaller than a coarse cell is
        found."""
        hb = self.beta_nodes[1] - self.beta_nodes[0]
        hr = self.r_nodes[1] - self.r_nodes[0]
        ub = (beta_eq - self.beta_nodes[0]) / hb
        ur = (r_eq - self.r_nodes[0]) / hr
        b = np.array([math.floor(ub), math.floor(ub) + 1])
        r = np.array([math.floor(ur), math.floor(ur) + 1])
        B, R = np.meshgrid(b, r, indexing="ij")
        return B.ravel(), R.ravel()

    def portrait(self, row, beta0: np.ndarray, r0: np.ndarray, record_every: int = 5):
        """Trajectories of one condition from the given initial states, with
        records every ``record_every`` steps, run to the horizon unless they
        leave the bounds (the settle stop is off so the curves reach the
        equilibrium). Returns (BatchResult, stable flags or None when there is
        no stable equilibrium, Equilibria of the row)."""
        row = np.asarray(row, float).reshape(1, 5)
        e0, ok = self.equilibria(row)
        rows = np.repeat(row, np.size(beta0), axis=0)
        rule = dataclasses.replace(self.stop_rule, settle=False, settle_beta_tol_rad=math.inf, settle_r_tol_radps=math.inf,
                                   settle_rear_slip_tol=math.inf)
        res = self.simulate(rows, np.asarray(beta0, float).ravel(), np.asarray(r0, float).ravel(), None,
                            record_every, stop=rule)
        if not ok[0]:
            return res, None, e0
        sub_e = _take(e0, np.array([0]))
        tabs = self._drift_tables(row, sub_e)
        n = rows.shape[0]
        stable = self.classify(res, rows, *(np.repeat(a, n, 0) for a in tabs))
        return res, stable, e0


def _take(e: Equilibria, idx: np.ndarray) -> Equilibria:
    return Equilibria(*(a[idx] for a in (e.found, e.stable, e.state, e.beta_rad, e.r_radps, e.ax_mps2,
                                         e.slip_rear, e.max_real_eig)))


def _interp_rows(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Row-wise linear interpolation of fp (n, 3) at x (n,) over increasing
    xp (n, 3), clamped at the ends. A segment with a NaN end (no stable
    equilibrium at that speed) gives NaN, which no tolerance test passes."""
    x0, x1, x2 = xp[:, 0], xp[:, 1], xp[:, 2]
    xc = np.clip(x, x0, x2)
    upper = xc > x1
    lo = np.where(upper, x1, x0)
    hi = np.where(upper, x2, x1)
    f_lo = np.where(upper, fp[:, 1], fp[:, 0])
    f_hi = np.where(upper, fp[:, 2], fp[:, 1])
    span = hi - lo
    w = np.where(span > 0, (xc - lo) / np.where(span > 0, span, 1.0), 0.0)
    return f_lo + w * (f_hi - f_lo)
