"""Controllers: design against python-control, the schedule, closed-loop stability, the predictor protocol."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.linalg import solve_continuous_lyapunov

import controllers
import flexarm_env  # noqa: F401 (registers FlexArm-v1)
from controllers import (
    DEFAULT_GRID,
    DesignParams,
    GainSchedule,
    OracleInfo,
    TwoLoopController,
    TwoLoopParams,
    closed_loop_matrix,
    design_gain,
    spectral_radius,
    tip_model,
)
from flexarm_env import dynamics
from flexarm_env.params import LinkParams, MotorParams

LINK, MOTOR = LinkParams(), MotorParams()
DENSE = np.linspace(1.0, 3.2, 23)  # the payload range and a little beyond the grid


# ---------------------------------------------------------------------------- design
def test_tip_model_is_the_linearization():
    m = 1.69
    a, b = tip_model(m, LINK, MOTOR, theta=0.3)
    state = dynamics.equilibrium_state(0.3, m, LINK)
    full, _ = dynamics.linearize(state, m, 0.0, LINK, MOTOR)
    assert_allclose(a, full[2:, 2:])
    assert_allclose(b[:, 0], full[2:, 0])
    assert_allclose(b[1, 0], LINK.stiffness / (m * LINK.length**2))
    # Its open-loop frequency is the held-motor small-oscillation frequency of the physics module.
    assert_allclose(math.sqrt(-a[1, 0]), dynamics.small_oscillation_frequency(state[2], m, LINK), rtol=1e-12)


@pytest.mark.parametrize("mass", [1.15, 1.69, 2.93])
def test_placed_poles_are_where_asked(mass):
    params = DesignParams(zeta=0.6, ratio=1.3)
    a, b = tip_model(mass, LINK, MOTOR)
    k = design_gain(mass, params, LINK, MOTOR)
    poles = np.sort_complex(np.linalg.eigvals(a - b @ k[None, :]))
    wn = 1.3 * math.sqrt(-a[1, 0])
    expected = np.sort_complex(np.roots([1.0, 2 * 0.6 * wn, wn**2]))
    assert_allclose(poles, expected, rtol=1e-9)


def _stationarity_and_residual(a, b, q, r, k):
    """``P`` of the gain ``k`` (its cost-to-go) and how far ``k`` and ``P`` are from the LQR optimum.

    ``P`` solves the closed-loop Lyapunov equation ``(A − BK)ᵀP + P(A − BK) + Q + KᵀRK = 0`` (scipy,
    independent of python-control). ``K`` is the LQR gain exactly when ``K = R⁻¹BᵀP``; then ``P``
    solves the CARE ``AᵀP + PA − PBR⁻¹BᵀP + Q = 0``. Returns ``P``, the relative deviation of ``K``
    from ``R⁻¹BᵀP`` and the CARE residual relative to the size of its terms.
    """
    p = solve_continuous_lyapunov((a - b @ k).T, -(q + k.T @ r @ k))
    gain = np.linalg.solve(r, b.T @ p)
    quad = p @ b @ gain
    residual = a.T @ p + p @ a - quad + q
    scale = 2 * np.linalg.norm(a.T @ p) + np.linalg.norm(quad) + np.linalg.norm(q)
    return p, np.abs(gain - k).max() / np.abs(k).max(), np.linalg.norm(residual) / scale


@pytest.mark.parametrize("mass", [1.15, 1.69, 2.93])
@pytest.mark.parametrize(("q_angle", "q_rate", "r_offset"), [(1.0, 1e-3, 1.0), (4.0, 1e-3, 0.5), (100.0, 0.1, 0.01)])
def test_lqr_gain_solves_the_riccati_equation(mass, q_angle, q_rate, r_offset):
    # Measured: K = R⁻¹BᵀP to 6e-13 relative, the CARE residual 1.2e-14 of its terms at most.
    params = DesignParams(method="lqr", q_angle=q_angle, q_rate=q_rate, r_offset=r_offset)
    a, b = tip_model(mass, LINK, MOTOR)
    q, r = np.diag([q_angle, q_rate]), np.array([[r_offset]])
    k = design_gain(mass, params, LINK, MOTOR)[None, :]
    assert np.all(np.linalg.eigvals(a - b @ k).real < 0)
    p, gain_error, residual = _stationarity_and_residual(a, b, q, r, k)
    assert_allclose(p, p.T, rtol=0, atol=1e-12 * np.abs(p).max())
    assert np.all(np.linalg.eigvalsh(0.5 * (p + p.T)) > 0)
    assert gain_error < 1e-10 and residual < 1e-12
    # and the check tells a stabilising gain that is not the optimum: 10 % more of it is far off
    # (measured: K off R⁻¹BᵀP by 8.7-9.0 %, the residual 8e-4 to 4e-3 of its terms)
    _, gain_error, residual = _stationarity_and_residual(a, b, q, r, 1.1 * k)
    assert gain_error > 1e-2 and residual > 1e-6


@pytest.mark.parametrize("params", [DesignParams(), DesignParams(zeta=0.5, ratio=1.2), DesignParams(method="lqr")])
def test_schedule_equals_direct_design_at_every_grid_point(params):
    schedule = GainSchedule.tip_loop(DEFAULT_GRID, params, LINK, MOTOR)
    for m in DEFAULT_GRID:
        assert_allclose(schedule(m), design_gain(m, params, LINK, MOTOR), rtol=1e-12, atol=1e-15)


def test_schedule_interpolates_and_holds_the_nearest_point_outside():
    schedule = GainSchedule((1.0, 2.0, 3.0), np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 9.0]]))
    assert_allclose(schedule(1.5), [1.0, 2.0])
    assert_allclose(schedule(2.75), [3.5, 7.5])
    assert_allclose(schedule(0.2), [0.0, 1.0])
    assert_allclose(schedule(7.0), [4.0, 9.0])
    with pytest.raises(ValueError, match="strictly increasing"):
        GainSchedule((1.0, 1.0), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="payload"):
        schedule(-1.0)


# ---------------------------------------------------------------------------- stability
@pytest.mark.parametrize("frame_skip", [1, 2, 5])
@pytest.mark.parametrize("motor_rate", [0.0, 1.0])
def test_scheduled_closed_loop_is_stable_over_the_payload_range(frame_skip, motor_rate):
    """Linearized plant + drive PID + controller, discretized as the env runs them, at every payload."""
    params = TwoLoopParams()
    schedule = GainSchedule.tip_loop(params.grid, params.design, LINK, MOTOR)
    for m in DENSE:
        for theta in (0.0, math.radians(45.0), math.radians(90.0)):
            mat = closed_loop_matrix(
                m, schedule(m), 1e-3 * frame_skip, params.rate_tau, LINK, MOTOR, theta=theta, motor_rate=motor_rate
            )
            assert spectral_radius(mat) < 1.0, (m, theta)


def test_fixed_gains_stay_stable_on_every_payload():
    k = design_gain(1.69, DesignParams(), LINK, MOTOR)
    for m in DENSE:
        assert spectral_radius(closed_loop_matrix(m, k, 1e-3, TwoLoopParams().rate_tau, LINK, MOTOR)) < 1.0, m


def test_tip_loop_damps_the_flexible_mode():
    """The open loop's slowest oscillatory mode (the tip) decays far faster with the tip loop."""

    def slowest_oscillation_decay(mat: np.ndarray) -> float:
        ev = np.linalg.eigvals(mat)
        s = np.log(ev[np.abs(ev) > 1e-12].astype(complex)) / 1e-3
        osc = s[np.abs(s.imag) > 5.0]
        return float(np.min(-osc.real))

    for m in (1.15, 1.69, 2.93):
        tau = TwoLoopParams().rate_tau
        open_loop = slowest_oscillation_decay(closed_loop_matrix(m, [0.0, 0.0], 1e-3, tau, LINK, MOTOR))
        closed = slowest_oscillation_decay(closed_loop_matrix(m, design_gain(m), 1e-3, tau, LINK, MOTOR))
        assert open_loop < 1.0  # the drive alone leaves a decay rate below 1/s
        assert closed > 15.0 * open_loop


def test_closed_loop_matrix_matches_the_simulated_env():
    """The linear model's predicted tip decay matches the env (noise off) after a hammer hit."""
    m = 1.69
    tau = TwoLoopParams().rate_tau
    # the linear model has no rate limit on the drive's offset: the env runs without one here
    env = gym.make("FlexArm-v1", scenario="exp3", payload=m, noise=False, offset_rate=float("inf")).unwrapped
    ctrl = controllers.make("fixed", dt=env.dt, offset_limit=env.offset_limit)
    obs, _ = env.reset(seed=0)
    tip = []
    for k in range(600):
        action, _ = ctrl.predict(obs, episode_start=k == 0)
        obs, *_, info = env.step(action)
        tip.append(info["theta_t"])
    tip = np.array(tip) - tip[-1]
    # Linear prediction: the hit gives Δθt' = I/(m l) from equilibrium at t = 0.2 s.
    mat = closed_loop_matrix(m, design_gain(m), 1e-3, tau, LINK, MOTOR)
    x = np.zeros(7)
    x[3] = 0.2 / (m * LINK.length)
    pred = []
    for _ in range(400):
        pred.append(x[2])
        x = mat @ x
    sim = tip[200:600]
    peak = np.max(np.abs(sim))
    assert_allclose(np.max(np.abs(pred)), peak, rtol=0.1)
    assert np.max(np.abs(np.array(pred) - sim)) < 0.15 * peak


# ---------------------------------------------------------------------------- registry and protocol
def test_registry_specs():
    names = controllers.available()
    assert names[:3] == ("open_loop", "fixed", "oracle")
    assert "adaptive:algebraic" in names
    assert isinstance(controllers.make("fixed", dt=1e-3), TwoLoopController)
    c = controllers.make("adaptive:algebraic", dt=1e-3)
    assert c.name == "adaptive:algebraic" and c.estimator is not None
    for bad, match in [
        ("bogus", "unknown controller family"),
        ("adaptive", "needs an argument"),
        ("fixed:x", "takes no argument"),
        ("adaptive:nope", "unknown estimator"),
        ("", "non-empty"),
    ]:
        with pytest.raises(ValueError, match=match):
            controllers.make(bad, dt=1e-3)
    with pytest.raises(ValueError, match="already registered"):
        controllers.register("fixed", lambda arg, **kw: None)


def test_bad_input_names_the_value():
    with pytest.raises(ValueError, match="dt"):
        TwoLoopController("fixed", 0.0)
    with pytest.raises(ValueError, match="payload_source"):
        TwoLoopController("sometimes", 1e-3)
    with pytest.raises(ValueError, match="estimator"):
        TwoLoopController("adaptive", 1e-3)
    with pytest.raises(ValueError, match="zeta"):
        DesignParams(zeta=0.0)
    with pytest.raises(ValueError, match="invalid_payload"):
        TwoLoopParams(invalid_payload="guess")
    c = TwoLoopController("fixed", 1e-3)
    with pytest.raises(ValueError, match="shape"):
        c.predict(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        c.predict(np.full(6, np.nan))


@pytest.mark.parametrize("spec", ["fixed", "adaptive:algebraic"])
def test_a_torque_dropout_holds_the_last_reading(spec):
    """A NaN torque (the hard tier's dropout) acts as the last reading held; the estimator rejects it.

    (The schedule's raw-fit rule is off: the estimator fed the held value has a new raw fit, the
    one that rejected the NaN keeps its last, and the two differ by design.)
    """
    env = gym.make("FlexArm-v1", scenario="exp1", payload="m2").unwrapped
    obs, _ = env.reset(seed=0)
    rows = [obs]
    for _ in range(300):
        obs, *_ = env.step(np.array([0.0], dtype=np.float32))
        rows.append(obs)
    k = 200
    dropped = [r.copy() for r in rows]
    dropped[k][2] = np.nan
    held = [r.copy() for r in rows]
    held[k][2] = rows[k - 1][2]
    runs, rejected = {}, {}
    for name, seq in (("dropped", dropped), ("held", held)):
        ctrl = controllers.make(spec, dt=env.dt, params=TwoLoopParams(raw_fit_rel_std=None))
        runs[name], rejected[name] = [], []
        for j, r in enumerate(seq):
            runs[name].append(float(ctrl.predict(r, episode_start=j == 0)[0][0]))
            rejected[name].append(ctrl.last_estimate.rejected if ctrl.last_estimate is not None else None)
    assert runs["dropped"][: k + 1] == runs["held"][: k + 1]
    if spec.startswith("adaptive"):  # the estimator saw the NaN, not the held value
        assert rejected["dropped"][k] is True and rejected["held"][k] is False
    assert all(math.isfinite(a) for a in runs["dropped"])
    ctrl = controllers.make(spec, dt=env.dt)
    with pytest.raises(ValueError, match="dropout"):
        ctrl.predict(dropped[k], episode_start=True)  # nothing to hold at an episode's first observation
    bad = rows[1].copy()
    bad[0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        ctrl.predict(bad)


def test_oracle_refuses_to_run_without_info():
    c = controllers.make("oracle", dt=1e-3)
    with pytest.raises(RuntimeError, match="observe_info"):
        c.predict(np.zeros(6, dtype=np.float32))


def test_open_loop_acts_zero_and_shapes_follow_the_observation():
    c = controllers.make("open_loop", dt=1e-3)
    a, state = c.predict(np.zeros(6, dtype=np.float32), state="s")
    assert a.shape == (1,) and a.dtype == np.float32 and a[0] == 0.0 and state == "s"
    fixed = controllers.make("fixed", dt=1e-3)
    a, _ = fixed.predict(np.zeros((1, 6), dtype=np.float32), episode_start=np.array([True]))
    assert a.shape == (1, 1)


def _episode_actions(ctrl, env, seed):
    obs, info = env.reset(seed=seed)
    actions, start, done = [], True, False
    while not done:
        ctrl.observe_info(info)
        a, _ = ctrl.predict(obs, episode_start=start)
        start = False
        actions.append(float(a[0]))
        obs, _, term, trunc, info = env.step(a)
        done = term or trunc
    return np.array(actions)


@pytest.mark.parametrize("spec", ["fixed", "oracle", "adaptive:algebraic"])
def test_episode_start_resets_the_controller(spec):
    """A second episode with the same seed gives the same actions: clock, filters, estimator reset."""
    env = gym.make("FlexArm-v1", scenario="exp1", payload="m3", scenario_kwargs={}).unwrapped
    ctrl = controllers.make(spec, dt=env.dt)
    first = _episode_actions(ctrl, env, seed=3)
    second = _episode_actions(ctrl, env, seed=3)
    assert np.any(first != 0.0)
    np.testing.assert_array_equal(first, second)


def test_clock_follows_the_control_period():
    """With frame_skip = 4 the controller's clock advances by env.dt = 4 ms per observation."""
    env = gym.make("FlexArm-v1", scenario="exp1", frame_skip=4).unwrapped
    ctrl = controllers.make("adaptive:algebraic", dt=env.dt)
    obs, info = env.reset(seed=0)
    for k in range(50):
        a, _ = ctrl.predict(obs, episode_start=k == 0)
        obs, *_, info = env.step(a)
    assert_allclose(ctrl.last_estimate.t, 49 * 4e-3)
    assert_allclose(info["time"], 50 * 4e-3)


def test_evaluate_policy_scores_the_controllers():
    """stable-baselines3's evaluate_policy runs every variant; the tip loop earns more reward."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    scores = {}
    for spec in ("open_loop", "fixed", "oracle", "adaptive:algebraic"):
        env = gym.make("FlexArm-v1", scenario="exp1", payload="m3")
        ctrl = controllers.make(spec, dt=env.unwrapped.dt)
        wrapped = Monitor(OracleInfo(env, ctrl) if ctrl.needs_info else env)
        mean, std = evaluate_policy(ctrl, wrapped, n_eval_episodes=1, deterministic=True)
        scores[spec] = mean
    assert scores["oracle"] > scores["open_loop"] / 5.0  # rewards are costs (negative): a fifth or less
    assert scores["oracle"] > scores["fixed"] > scores["open_loop"]
    assert scores["adaptive:algebraic"] > scores["fixed"]
