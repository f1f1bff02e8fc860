"""The design model of a configuration against the simulated plant it linearizes.

- frequency response from the command offset to the strain-gauge reading, the tip and the encoder,
  against noise-free sine runs of the env on every tier (gain within 10 %, phase within 10°);
- the first mode on the paper tier against the two-mass formula of the link on the drive's spring;
- the static gains against the simulation's own equilibrium;
- the beam's central differences against the lumped plant's analytic Jacobian, and their step;
- bad arguments.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.design_model import design_model
from flexarm_env import beam, dynamics, presets
from flexarm_env.linearization import OUTPUTS, _beam_jacobians, linear_model, plant_jacobians
from flexarm_env.params import FaultParams
from flexarm_env.plant import BeamPlant, make_plant
from flexarm_env.scenarios import Scenario
from flexarm_env.trajectories import Trajectory
from flexarm_env.vector_env import FlexArmVectorEnv

POSE = math.pi / 4  # gravity's stiffness m g l sin θ is in play, and 5 kg stays below the strain limit
AMPLITUDE = 1e-3  # rad: 5× the rig's backlash (0.2 mrad), reduced where the teeth would separate
DURATION, RAMP, FIT_FROM = 1.5, 0.3, 0.6  # s: run, raised-cosine fade-in, start of the fit window


def _config(tier: str):
    return presets.get(tier).replace(noise=False, faults=FaultParams())


def _structural_modes(model) -> np.ndarray:
    """Natural frequencies (rad/s) of the lightly damped modes (the beam's, not the drive's)."""
    wn, zeta = model.modes()
    return wn[zeta < 0.3]


def _test_frequencies(model, lumped: bool) -> np.ndarray:
    """Below and above the first mode, then up to 5× it (paper) or up to just under the second mode."""
    modes = _structural_modes(model)
    w1 = modes[0]
    omega = [0.3 * w1, 0.6 * w1, 1.6 * w1, 2.5 * w1, 5.0 * w1]
    if not lumped:
        omega += list(np.geomspace(5.0 * w1, 0.92 * modes[1], 3)[1:])
    return np.array(omega)


def _amplitudes(model, config, omega: np.ndarray) -> np.ndarray:
    """``AMPLITUDE``, or less where the model's gear torque would swing beyond half its preload.

    The model takes the backlash as the teeth's contact stiffness, which holds while gravity keeps
    them pressed; near the rig's second mode at 0.5 kg a 1 mrad offset would part them (the
    response is then 42 % and 28° off the linear one at 107 Hz).
    """
    lin = model.linear
    if "theta_b" not in lin.states:
        return np.full(omega.shape, AMPLITUDE)
    motor = config.motor_params
    i_m, i_b = lin.states.index("theta_m"), lin.states.index("theta_b")
    delta0 = lin.operating_point[0] - lin.operating_point[i_b]
    preload = float(beam.gear_torque(delta0, 0.0, motor))
    h = 1e-7  # the gear torque is linear in contact: central differences are exact
    stiffness = float(beam.gear_torque(delta0 + h, 0.0, motor) - beam.gear_torque(delta0 - h, 0.0, motor)) / (2 * h)
    damping = float(beam.gear_torque(delta0, h, motor) - beam.gear_torque(delta0, -h, motor)) / (2 * h)
    eye = np.eye(len(lin.a))
    swing = []
    for w in omega:
        x = np.linalg.solve(np.exp(1j * w * lin.dt) * eye - lin.a, lin.b[:, 0])
        swing.append(abs(stiffness * (x[i_m] - x[i_b]) + damping * (x[i_m + 1] - x[i_b + 1])))
    return np.minimum(AMPLITUDE, 0.5 * abs(preload) / np.array(swing))


def _sine_runs(config, payload: float, omega: np.ndarray) -> dict[str, np.ndarray]:
    """Gain and phase (complex, per rad of offset) fitted on noise-free sine runs, one arm per frequency.

    The offset ``A sin(ωt)`` (:func:`_amplitudes`) fades in over ``RAMP``; after ``FIT_FROM`` each
    output is fitted by least squares on ``sin ωt``, ``cos ωt``, a constant and the first mode's
    free response (its frequency and decay from the model), which a short run still holds.
    """
    model = design_model(config, payload, POSE)
    amplitude = _amplitudes(model, config, omega)
    scenario = Scenario("hold", DURATION, Trajectory(POSE), payload)
    env = FlexArmVectorEnv(len(omega), config=config.replace(scenario=scenario), backend="numpy")
    obs, info = env.reset(seed=0)
    dt = config.dt
    steps = int(round(DURATION / dt))
    rows = {"gauge": [obs[:, 2]], "encoder": [obs[:, 0]], "tip": [info["theta_t"]]}
    for k in range(steps - 1):
        t = k * dt
        fade = 0.5 - 0.5 * math.cos(math.pi * min(1.0, t / RAMP))
        offset = fade * amplitude * np.sin(omega * t)
        obs, _, terminated, _, info = env.step((offset / config.offset_limit)[:, None])
        assert not terminated.any(), info.get("failure")
        rows["gauge"].append(obs[:, 2])
        rows["encoder"].append(obs[:, 0])
        rows["tip"].append(info["theta_t"])
    t = np.arange(steps) * dt
    window = t >= FIT_FROM
    tw = t[window] - FIT_FROM
    wn, zeta = model.modes()
    s1 = complex(-zeta[0] * wn[0], wn[0] * math.sqrt(1 - zeta[0] ** 2))
    free = np.exp(s1.real * tw)
    out = {}
    for name, values in rows.items():
        y = np.array(values, dtype=float)[window]
        fits = []
        for i, w in enumerate(omega):
            basis = np.stack(
                [
                    np.sin(w * t[window]),
                    np.cos(w * t[window]),
                    np.ones(tw.size),
                    free * np.sin(s1.imag * tw),
                    free * np.cos(s1.imag * tw),
                ],
                axis=1,
            )
            coef, *_ = np.linalg.lstsq(basis, y[:, i], rcond=None)
            fits.append(complex(coef[0], coef[1]) / amplitude[i])
        out[name] = np.array(fits)
    return out


@pytest.mark.parametrize(
    ("tier", "payload", "frame_skip"),
    [
        ("paper", 0.5, 1),
        ("paper", 1.69, 1),
        ("paper", 5.0, 1),
        ("paper", 1.69, 5),
        ("rig", 0.5, 1),
        ("rig", 5.0, 1),
        ("hard", 1.69, 1),
    ],
)
def test_frequency_response_matches_sine_runs(tier: str, payload: float, frame_skip: int) -> None:
    config = _config(tier).replace(frame_skip=frame_skip)
    model = design_model(config, payload, POSE)
    omega = _test_frequencies(model, config.lumped)
    measured = _sine_runs(config, payload, omega)
    for name in ("gauge", "tip", "encoder"):
        predicted = model.frequency_response(name, omega)
        ratio = measured[name] / predicted
        gain_error = np.abs(np.abs(ratio) - 1.0)
        phase_error = np.degrees(np.abs(np.angle(ratio)))
        report = ", ".join(
            f"{w / (2 * math.pi):.1f} Hz: {g:.1%} {p:.1f}°" for w, g, p in zip(omega, gain_error, phase_error)
        )
        assert np.all(gain_error < 0.10), f"{tier} {payload} kg {name} gain: {report}"
        assert np.all(phase_error < 10.0), f"{tier} {payload} kg {name} phase: {report}"


@pytest.mark.parametrize("payload", [0.5, 1.15, 1.69, 2.93, 5.0])
@pytest.mark.parametrize("theta", [0.0, POSE, 1.2])
def test_first_mode_is_the_link_on_the_drives_spring(payload: float, theta: float) -> None:
    """Paper tier: the tip mode of eq. (1) with the motor on the drive's position spring ``Kp``.

    Undamped two-mass system ``[J, m l²]`` with stiffness ``[[Kp + c, −c], [−c, c − m g l sin θ]]``;
    the drive's damping, integrator and sampling move it by < 0.5 %, while the clamped formula
    ``sqrt((c − m g l sin θ) / (m l²))`` is more than 3 % high.
    """
    config = presets.get("paper")
    link, motor = config.link, config.motor_params
    omega, zeta = design_model(config, payload, theta).first_mode()
    ml2 = payload * link.length**2
    gravity = payload * link.gravity * link.length * math.sin(theta)
    clamped = math.sqrt((link.stiffness - gravity) / ml2)
    mass = np.diag([motor.inertia, ml2])
    stiffness = np.array([[motor.kp + link.stiffness, -link.stiffness], [-link.stiffness, link.stiffness - gravity]])
    two_mass = math.sqrt(min(np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real))
    assert omega == pytest.approx(two_mass, rel=0.01)
    assert omega < 0.97 * clamped
    assert 0.0 < zeta < 0.05


@pytest.mark.parametrize("tier", ["paper", "rig"])
@pytest.mark.parametrize("payload", [0.5, 1.69, 5.0])
def test_static_gain_is_the_equilibriums(tier: str, payload: float) -> None:
    """DC gain from the offset to each output = the slope of the simulation's equilibrium in the command."""
    config = _config(tier)
    lin = linear_model(config, payload, POSE)
    dc = lin.c @ np.linalg.solve(np.eye(len(lin.a)) - lin.a, lin.b[:, 0])
    plant = make_plant(config.link, config.motor_params)
    data = plant.payload_data(np.array([payload]))
    h = 1e-5

    def rest(theta: float) -> dict[str, float]:
        state, _, torque = plant.equilibrium(theta, payload)
        x = tuple(np.array([v]) for v in state)
        gauge = float(np.ravel(plant.gauge(x, data, np.array([torque])))[0])
        return {
            "gauge": gauge,
            "gauge_true": gauge,
            "encoder": state[plant.base_index],
            "motor": state[0],
            "tip": state[2],
        }

    up, down = rest(POSE + h), rest(POSE - h)
    for name, value in up.items():
        slope = (value - down[name]) / (2 * h)
        assert dc[OUTPUTS.index(name)] == pytest.approx(slope, rel=1e-5, abs=1e-6), name
    assert dc[OUTPUTS.index("encoder_rate")] == pytest.approx(0.0, abs=1e-9)
    assert dc[OUTPUTS.index("motor")] == pytest.approx(1.0, rel=1e-9)  # the drive's integrator
    assert lin.gauge == pytest.approx(rest(POSE)["gauge"], rel=1e-12)


def test_beam_differences_are_the_lumped_jacobian() -> None:
    """The beam's right-hand side without mass or backlash is eq. (1): its differences equal the analytic Jacobian."""
    config = presets.get("paper")
    payload, theta = 1.69, POSE
    beam_plant = BeamPlant(config.link, config.motor_params)
    state, _, torque = beam_plant.equilibrium(theta, payload)
    x0 = np.array(state)
    x0[1] = 0.5  # the motor in motion (friction slope B)
    a, b, c, d = _beam_jacobians(beam_plant, x0, payload, torque)
    a_ref, b_ref = dynamics.linearize(x0, payload, torque, config.link, config.motor_params)
    np.testing.assert_allclose(a, a_ref, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(b, b_ref, rtol=1e-7, atol=1e-9)
    a_l, b_l, c_l, d_l, _, _ = plant_jacobians(config, payload, theta)
    np.testing.assert_allclose(c, c_l, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(d, d_l, atol=1e-9)


def test_beam_differences_do_not_depend_on_the_step() -> None:
    """On the rig (beam with mass, gear in contact) the Jacobians are linear but for gravity's ``cos``: step-free."""
    config = presets.get("rig")
    plant = BeamPlant(config.link, config.motor_params)
    state, _, torque = plant.equilibrium(POSE, 1.69)
    x0 = np.array(state)
    x0[1] = x0[5] = 0.5
    fine = _beam_jacobians(plant, x0, 1.69, torque, step=1e-6)
    coarse = _beam_jacobians(plant, x0, 1.69, torque, step=1e-5)
    for f, c in zip(fine, coarse):
        np.testing.assert_allclose(f, c, rtol=1e-6, atol=1e-6 * np.max(np.abs(f)))
    # the gear rows are the contact's stiffness and damping
    a = fine[0]
    motor = config.motor_params
    assert a[1, 0] * motor.inertia == pytest.approx(-motor.gear_stiffness, rel=1e-8)
    assert a[1, 4] * motor.inertia == pytest.approx(motor.gear_stiffness, rel=1e-8)
    assert a[1, 5] * motor.inertia == pytest.approx(motor.gear_damping, rel=1e-6)
    assert beam.BeamModel(config.link, config.motor_params).backlash


def test_limits_and_period_are_the_configs() -> None:
    config = presets.get("rig").replace(offset_limit=0.05, offset_rate=3.0, frame_skip=4)
    model = design_model(config, 2.0, 0.3)
    assert (model.offset_limit, model.offset_rate) == (0.05, 3.0)
    assert model.dt == model.system.dt == pytest.approx(4e-3)
    assert model.system.input_labels == ["offset"]
    assert model.system.output_labels == list(OUTPUTS)
    assert model.system.nstates == len(model.linear.states)


@pytest.mark.parametrize(
    ("changes", "payload", "theta", "match"),
    [
        ({"motor": "ideal"}, 1.69, 0.0, "servo"),
        ({"control_mode": "torque"}, 1.69, 0.0, "motor_position"),
        ({}, "m2", 0.0, "'m2'"),
        ({}, 0.1, 0.0, "0.1"),
        ({}, 1.69, math.nan, "nan"),
    ],
)
def test_bad_arguments(changes: dict, payload, theta: float, match: str) -> None:
    config = presets.get("rig").replace(**changes)
    with pytest.raises(ValueError, match=match):
        design_model(config, payload, theta)


def test_bad_queries() -> None:
    model = design_model(presets.get("paper"), 1.69)
    with pytest.raises(ValueError, match="Nyquist"):
        model.frequency_response("gauge", np.array([4000.0]))
    with pytest.raises(ValueError, match="'torque'"):
        model.output("torque")
    with pytest.raises(ValueError, match="motor_rate"):
        design_model(presets.get("paper"), 1.69, motor_rate=math.inf)
