"""Phase-portrait classification physics (monitor.regions.portrait /
equilibrium): the issue's done-when checks on freshly computed regions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage
from scipy.integrate import solve_ivp

from monitor.regions.config import TableConfig
from monitor.regions.portrait import ConditionSolver
from monitor.regions.region import Region, StateGrid
from monitor.regions.table import STATUS_NO_STABLE_EQUILIBRIUM, STATUS_SIMULATED
from monitor.tires.config import TireConfig
from monitor.tires.factory import axle_tire_models
from monitor.vehicle.fivedof import FiveDofModel
from monitor.vehicle.integrate import Status, StopRule
from monitor.vehicle.params import DrivelineParams, VehicleParams

KMH = 1 / 3.6
DEG = math.pi / 180


@pytest.fixture(scope="module")
def solver():
    v = VehicleParams()
    front, rear = axle_tire_models(TireConfig(), v)
    return ConditionSolver(FiveDofModel(v, front, rear), TableConfig(), driveline=DrivelineParams())


@pytest.fixture(scope="module")
def grid(solver):
    return StateGrid(solver.beta_nodes, solver.r_nodes)


def row(mu, kmh, steer_deg, torque, bias):
    return np.array([mu, kmh * KMH, steer_deg * DEG, torque, bias])


def near_boundary(mask: np.ndarray, cells: int = 1) -> np.ndarray:
    """Nodes within ``cells`` grid cells (8-neighbourhood) of a node of the other class."""
    st = np.ones((3, 3), bool)
    inner = ndimage.binary_erosion(mask, st, iterations=cells, border_value=1)
    outer = ndimage.binary_dilation(mask, st, iterations=cells)
    return outer & ~inner


def test_no_excitation_straight_ahead_mu1(solver, grid):
    res = solver.solve(row(1.0, 55, 0, 0, 0.5)[None])
    assert res.status[0] == STATUS_SIMULATED
    assert np.allclose(res.equilibrium[0], 0.0, atol=1e-9)  # straight ahead: beta = r = 0
    reg = Region(grid, res.masks[0])
    B, R = grid.mesh()
    neighbourhood = (np.abs(B) <= 5 * DEG) & (np.abs(R) <= 15 * DEG)
    assert reg.mask[neighbourhood].all()
    assert reg.margin(0.0, 0.0) > 0.2
    # far states: large side slip that the yaw rate does not turn into
    # (beta' ~ ay / vx - r: a yaw rate of the other sign feeds the slip)
    for b, r in ((20, -60), (-20, 60), (20, 0), (-20, 0), (10, -60)):
        assert not reg.contains(b * DEG, r * DEG), (b, r)
    # large side slip with a yaw rate that turns the car into the slide recovers
    assert reg.contains(15 * DEG, 60 * DEG) and reg.contains(-15 * DEG, -60 * DEG)
    assert 0.2 < reg.area_fraction() < 0.9


def test_region_shrinks_as_mu_falls(solver):
    """The same 400 Nm on less friction: a smaller region in (beta, r)
    (each condition's grid is mu times the stored one: physical area = nodes
    x mu^2), and the lower-friction region lies inside the higher-friction
    one (its inner nodes, mapped to physical states, are inside)."""
    mus = (1.0, 0.6, 0.4, 0.3)
    rows = np.stack([row(mu, 55, 0, 400, 0.5) for mu in mus])
    res = solver.solve(rows)
    area = res.masks.sum(axis=(1, 2)) * np.square(mus)
    assert np.all(np.diff(area) < 0), area
    for k in range(len(mus) - 1):
        hi = Region(StateGrid(*solver.state_nodes(rows[k])), res.masks[k])
        lo_grid = StateGrid(*solver.state_nodes(rows[k + 1]))
        B, R = lo_grid.mesh()
        inner = res.masks[k + 1] & ~near_boundary(res.masks[k + 1], 2)
        assert hi.contains_many(B[inner], R[inner]).all()


def test_phase_portrait_is_self_similar_in_mu(solver):
    """The same lateral and rear utilization on friction 1.0 and 0.4 from
    states scaled by mu: beta(t) / mu and r(t) / mu coincide (the Magic
    Formula's force at slip s on friction mu is mu times the force at s / mu
    on friction 1), to within a few percent of the state range over 2 s, and
    the stored regions, in the grid coordinates they share, agree up to
    boundary nodes. This is what the lookup's state scaling rests on."""
    from monitor.regions.axes import normalization_for, physical_rows

    norm = normalization_for(solver.model.vehicle)
    util = np.array([[1.0, 55 * KMH, 0.3, 0.4, 0.5], [0.4, 55 * KMH, 0.3, 0.4, 0.5]])
    rows = physical_rows("utilization", norm, util)
    beta0 = np.array([2.0, -3.0, 5.0]) * DEG
    r0 = np.array([10.0, -6.0, 20.0]) * DEG
    traj = []
    for k, mu in enumerate((1.0, 0.4)):
        rr = np.repeat(rows[k:k + 1], beta0.size, axis=0)
        res = solver.simulate(rr, mu * beta0, mu * r0, None, record_every=20, stop=StopRule.never())
        rec = res.records
        traj.append((np.arctan2(rec[:, :, 1], rec[:, :, 0]) / mu, rec[:, :, 2] / mu))
    (b1, r1), (b4, r4) = traj
    assert np.max(np.abs(b1 - b4)) < 0.05 * 20 * DEG
    assert np.max(np.abs(r1 - r4)) < 0.05 * 60 * DEG
    m = solver.solve(rows).masks
    differ = m[0] != m[1]
    assert not (differ & ~near_boundary(m[0]) & ~near_boundary(m[1])).any()
    assert differ.sum() <= 0.05 * m[0].sum()


@pytest.mark.parametrize("bias", [0.3, 0.5])
def test_region_shrinks_as_rear_braking_torque_grows(solver, bias):
    rows = np.stack([row(0.5, 55, 0, t, bias) for t in (0, 400, 800, 1200)])
    res = solver.solve(rows)
    sizes = np.where(res.status == STATUS_SIMULATED, res.masks.sum(axis=(1, 2)), 0)
    assert np.all(np.diff(sizes) <= 0) and sizes[-1] < sizes[0], sizes
    assert np.all(np.diff(sizes)[sizes[1:] > 0] < 0)


def test_more_rear_braking_is_less_stable(solver):
    rows = np.stack([row(0.5, 55, 20, 800, b) for b in (0.3, 0.4, 0.5)])
    sizes = solver.solve(rows).masks.sum(axis=(1, 2))
    assert sizes[0] < sizes[1] < sizes[2], sizes


def test_empty_where_no_stable_equilibrium(solver):
    """mu 0.2 with 840 Nm of rear brake: more than the rear tires can carry
    (mu Fzr Re ~ 470 Nm), so the rear wheels lock: no equilibrium, and a
    simulation from straight ahead indeed locks or spins."""
    r_ = row(0.2, 55, 0, 1200, 0.3)
    e, ok = solver.equilibria(r_[None])
    assert not ok[0]
    res = solver.solve(r_[None])
    assert res.status[0] == STATUS_NO_STABLE_EQUILIBRIUM
    assert not res.masks[0].any() and res.n_simulated[0] == 0
    res, stable, _ = solver.portrait(r_, np.array([0.0, 0.5 * DEG]), np.array([0.0, 0.0]), record_every=0)
    assert stable is None  # no equilibrium to converge to
    assert res.status[0] == Status.REAR_LOCK  # exactly straight: the rear locks, the car does not yaw
    assert res.status[1] in (Status.BETA_BOUND, Status.YAW_BOUND, Status.REAR_LOCK)  # perturbed: it spins


def test_equilibria_do_not_depend_on_the_batch(solver):
    """A condition on a frictionless road (mu 0: no tire force, a singular
    Jacobian) in the batch leaves every other row's equilibrium, eigenvalues
    and all, bit for bit as when solved alone: the builder finds equilibria
    in batches whose make-up depends on the grid and on a resumed build."""
    rows = np.stack([row(0.8, 72, 17, 600, 0.5), row(0.5, 54, -11, 300, 0.4)])
    alone, _ = solver.equilibria(rows)
    mixed, _ = solver.equilibria(np.vstack([rows, row(0.0, 72, 17, 600, 0.5)[None]]))
    for name in ("state", "max_real_eig", "slip_rear", "ax_mps2"):
        a, b = getattr(alone, name), getattr(mixed, name)[:2]
        assert np.array_equal(a, b, equal_nan=True), (name, a - b)


def test_equilibrium_is_steady_and_matches_linear_theory(solver):
    """Small steering, no excitation: the equilibrium yaw rate is the linear
    one, vx delta / (L + K_us vx^2), and the state derivatives vanish."""
    v = solver.model.vehicle
    r_ = row(1.0, 50, 10, 0, 0.5)
    e, ok = solver.equilibria(r_[None])
    assert ok[0]
    vx = r_[1]
    delta = r_[2] / v.steering_ratio
    r_lin = vx * delta / (v.wheelbase_m + v.understeer_gradient() * vx * vx)
    assert e.r_radps[0] == pytest.approx(r_lin, rel=0.03)
    xdot = solver.model.derivatives(e.state, solver.inputs(r_[None]))
    assert np.all(np.abs(xdot[0, 1:]) < 1e-5)
    assert e.max_real_eig[0] < 0


def test_point_reflection_symmetry_to_the_grid_cell(solver):
    rows = np.stack([row(0.6, 60, 30, 400, 0.4), row(0.6, 60, -30, 400, 0.4)])
    res = solver.solve(rows)
    pos, neg = res.masks
    assert res.equilibrium[1] == pytest.approx(-res.equilibrium[0], abs=1e-6)
    differ = pos[::-1, ::-1] != neg
    assert not (differ & ~near_boundary(neg)).any()
    assert differ.sum() <= 0.02 * neg.sum()


def test_straight_ahead_region_is_point_symmetric(solver):
    m = solver.solve(row(0.5, 80, 0, 600, 0.4)[None]).masks[0]
    assert np.array_equal(m, m[::-1, ::-1])


def test_refinement_equals_brute_force(solver):
    rows = np.stack([row(1.0, 55, 0, 0, 0.5), row(0.5, 55, 0, 400, 0.5), row(0.4, 80, 10, 800, 0.4),
                     row(0.3, 20, 45, 200, 0.3), row(0.8, 100, 20, 600, 0.7)])
    fine = solver.solve(rows, stride=4)
    brute = solver.solve(rows, stride=1)
    assert np.array_equal(fine.masks, brute.masks)
    assert fine.n_simulated.sum() < 0.4 * brute.n_simulated.sum()


def test_front_inertia_includes_the_driveline_in_gear(solver):
    from monitor.vehicle.driveline import front_axle_inertia_for_speed

    rows = np.stack([row(0.5, 20, 0, 400, 0.5), row(0.5, 120, 0, 400, 0.5)])
    jf = np.asarray(solver.inputs(rows).front_inertia_kgm2)
    v, d = solver.model.vehicle, solver.driveline
    assert jf[0] > jf[1] > 2 * v.wheel_inertia_kgm2  # low gear at low speed reflects more engine inertia
    assert jf[1] == pytest.approx(front_axle_inertia_for_speed(v, d, rows[1, 1])[1])


def test_t_zero_conditions_share_one_solution(solver):
    rows = np.stack([row(0.5, 55, 20, 0, b) for b in (0.3, 0.5, 0.7)])
    res = solver.solve(rows)
    assert np.array_equal(res.masks[0], res.masks[1]) and np.array_equal(res.masks[1], res.masks[2])
    assert (res.n_simulated > 0).sum() == 1


def _fresh_stable(solver, r_, beta0, r0, dt):
    """Classify initial states by a fresh simulation with another step size."""
    import dataclasses

    from monitor.regions.config import BuilderSettings

    fresh = ConditionSolver(solver.model, dataclasses.replace(solver.table, builder=BuilderSettings(dt_s=dt)),
                            driveline=solver.driveline)
    res, stable, _ = fresh.portrait(r_, beta0, r0, record_every=0)
    return stable, res


@pytest.mark.parametrize("cond", [(1.0, 55, 0, 0, 0.5), (0.5, 55, 0, 400, 0.5), (0.4, 70, 20, 600, 0.4),
                                  (0.8, 30, 60, 800, 0.6)])
def test_table_membership_matches_fresh_simulation(solver, cond):
    """Random (off-grid) initial states, simulated afresh at dt = 1 ms: at least
    98 % agreement with the region away from its boundary, and never 'stable'
    in the region where the fresh run is unstable, outside one cell of the boundary."""
    r_ = row(*cond)
    grid = StateGrid(*solver.state_nodes(r_))  # this condition's own grid
    reg = Region(grid, solver.solve(r_[None]).masks[0])
    rng = np.random.default_rng(11)
    n = 400
    b = rng.uniform(grid.beta_rad[0], grid.beta_rad[-1], n)
    r = rng.uniform(grid.r_radps[0], grid.r_radps[-1], n)
    stable, _ = _fresh_stable(solver, r_, b, r, 0.001)
    table = reg.contains_many(b, r)
    nb = near_boundary(reg.mask)
    hb = grid.beta_rad[1] - grid.beta_rad[0]
    hr = grid.r_radps[1] - grid.r_radps[0]
    i = np.clip(((b - grid.beta_rad[0]) / hb).astype(int), 0, grid.shape[0] - 2)
    j = np.clip(((r - grid.r_radps[0]) / hr).astype(int), 0, grid.shape[1] - 2)
    away = ~(nb[i, j] | nb[i + 1, j] | nb[i, j + 1] | nb[i + 1, j + 1])
    assert away.sum() > 0.5 * n
    agree = (table == stable)[away].mean()
    assert agree >= 0.98, agree
    assert not (table & ~stable & away).any()


def test_classification_agrees_with_scipy_reference(solver):
    """A few trajectories against scipy's Radau (exact load transfer): same
    verdict by the same bounds."""
    r_ = row(0.5, 55, 0, 400, 0.4)
    e, ok = solver.equilibria(r_[None])
    inputs = solver.inputs(r_[None])
    cases = [(b * DEG, r * DEG) for b, r in ((0, 0), (6, 30), (-14, -40), (10, -30), (-8, 45), (18, 0))]
    beta0 = np.array([c[0] for c in cases])
    r0 = np.array([c[1] for c in cases])
    stable, _ = _fresh_stable(solver, r_, beta0, r0, solver.dt)
    assert stable.tolist() == [True, True, True, False, False, False]
    f = solver.model.ode(inputs)

    def beta_bound(t, y):
        return 30 * DEG - abs(math.atan2(y[1], y[0]))

    def yaw_bound(t, y):
        return 2.0 - abs(y[2])

    beta_bound.terminal = yaw_bound.terminal = True
    for k, (b, r) in enumerate(cases):
        x0 = solver.model.free_rolling_state(r_[1], b, r, r_[2] / solver.model.vehicle.steering_ratio)[0]
        sol = solve_ivp(f, (0.0, 3.0), x0, method="Radau", rtol=1e-6, atol=[1e-6, 1e-6, 1e-7, 1e-5, 1e-5],
                        events=(beta_bound, yaw_bound))
        assert sol.success
        diverged = sol.status == 1  # a bound was hit
        beta_end = math.atan2(sol.y[1, -1], sol.y[0, -1])
        settled = abs(beta_end - e.beta_rad[0]) < 1 * DEG and abs(sol.y[2, -1] - e.r_radps[0]) < 3 * DEG
        assert stable[k] == (settled and not diverged), (b, r)


def test_a_car_braked_to_a_stop_is_stable_a_spinning_one_is_not(solver):
    """Pure rear braking (u_r 0.45, no front drive) at 20 km/h in a turn (u_y
    0.2, a steering-wheel angle of 170 deg) slows the car below the 5 km/h
    speed floor within the horizon: from the steady state that is stable (the
    yaw rate follows the kinematic vx tan(delta) / L down to the floor), for
    either turn direction; from a state far from the equilibrium (beta
    15 deg, yaw rate against the steering) it is unstable."""
    from monitor.regions.axes import normalization_for, physical_rows

    node = physical_rows("utilization", normalization_for(solver.model.vehicle),
                         np.array([[1.0, 20 / 3.6, 0.2, 0.45, 0.0]]))[0]
    mirrored = node.copy()
    mirrored[2] = -mirrored[2]
    rows = np.array([node, mirrored, node])
    e, ok = solver.equilibria(rows)
    assert ok.all()
    beta0 = np.append(e.beta_rad[:2], math.radians(15.0))
    r0 = np.append(e.r_radps[:2], -1.5)
    res = solver.simulate(rows, beta0, r0, (e.beta_rad, e.r_radps, e.slip_rear))
    assert (res.status[:2] == Status.SLOW).all()  # the excitation brakes the car below the floor
    assert solver.classify_states(rows, beta0, r0).tolist() == [True, True, False]


def test_a_rear_wheel_that_locks_after_the_body_settled_is_unstable(solver):
    """At the full rear capacity on mu 0.2 (u_r 1.0, u_y 0.4, u_f 0.95, 60 km/h)
    a start a little off the equilibrium (beta -0.2..1.4 deg, r 3-4 deg/s)
    brings beta and r within the settle tolerances while the rear wheel still
    slides past its equilibrium slip towards the force peak; simulated to the
    horizon it locks 0.5 s in. Judged by the body states alone the trajectory
    settles (0.3-0.7 s); with the rear slip in the settle test it does not,
    and it is unstable. The equilibrium itself stays stable."""
    import dataclasses

    from monitor.regions.axes import normalization_for, physical_rows

    row = physical_rows("utilization", normalization_for(solver.model.vehicle),
                        np.array([[0.2, 60 / 3.6, 0.4, 1.0, 0.95]]))
    e, ok = solver.equilibria(row)
    assert ok[0] and -0.05 < e.slip_rear[0] < 0.0
    b0 = np.radians([-0.2, 0.0, 0.4, 1.0, 1.4])
    r0 = np.radians([3.0, 3.6, 4.2, 3.6, 3.6])
    rows = np.repeat(row, b0.size, axis=0)
    nan = np.full(b0.size, np.nan)
    free = solver.simulate(rows, b0, r0, (nan, nan, nan))
    assert (free.status == Status.REAR_LOCK).all()
    body_only = dataclasses.replace(solver.stop_rule, settle_rear_slip_tol=math.inf)
    target = (np.repeat(e.beta_rad, b0.size), np.repeat(e.r_radps, b0.size))
    assert (solver.simulate(rows, b0, r0, target, stop=body_only).status == Status.SETTLED).all()
    assert not solver.classify_states(rows, b0, r0).any()
    assert solver.classify_states(row, e.beta_rad, e.r_radps).all()


def test_the_speed_drift_follows_the_body_frame_rate_of_vx(solver):
    """The equilibria along the horizon's speed drift are tabulated at the
    body-frame rate of vx, ax + r vy. In a 20 km/h turn on mu 0.45 (u_y 0.5,
    u_r 0.8, u_f 0.6) the net force brakes a little (ax < 0) while the yaw rate
    turns the lateral velocity into forward speed (vx' > 0): the speeds
    tabulated rise. With more front drive (52.5 km/h, u_f 0.95) the car,
    simulated from its equilibrium, gains 7 km/h over the horizon, within 40 %
    of the drift's prediction."""
    from monitor.regions.axes import normalization_for, physical_rows

    norm = normalization_for(solver.model.vehicle)
    row = physical_rows("utilization", norm, np.array([[0.45, 20 / 3.6, 0.5, 0.8, 0.6]]))
    ce = solver.condition_equilibria(row)
    assert ce.ok[0] and ce.e0.ax_mps2[0] < 0.0 < ce.e0.ax_mps2[0] + ce.e0.r_radps[0] * ce.e0.state[0, 1]
    assert ce.speeds[0, 0] == row[0, 1] and ce.speeds[0, 2] > row[0, 1] + 0.2

    row = physical_rows("utilization", norm, np.array([[0.45, 52.5 / 3.6, 0.5, 0.85, 0.95]]))
    ce = solver.condition_equilibria(row)
    nan = np.full(1, np.nan)
    free = solver.simulate(row, ce.e0.beta_rad, ce.e0.r_radps, (nan, nan, nan))
    gained, predicted = free.x_final[0, 0] - row[0, 1], ce.speeds[0, 2] - row[0, 1]
    assert free.status[0] == Status.HORIZON and 1.5 < gained and abs(gained - predicted) < 0.4 * predicted
