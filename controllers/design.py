"""Gain design for the tip loop on the linearized plant (python-control).

The tip loop sees the drive-held motor angle ``θm`` as its input. Its model is read off
:func:`flexarm_env.dynamics.linearize` (never re-derived): the tip rows of the Jacobian,

    d/dt [θt, θt'] = A_t [θt, θt'] + B_t θm,   A_t = A[2:, 2:],  B_t = A[2:, 0:1],

so ``B_t = [0, c/(m l²)]`` and ``A_t`` holds the gravity-softened stiffness and the beam
damping. The design places the tip poles (``control.place``) at ``ratio · ω0`` with damping
ratio ``zeta`` (``ω0`` the open-loop tip frequency at the design angle), or solves an LQR
(``control.lqr``) with the weights of :class:`DesignParams`.

:func:`closed_loop_matrix` assembles the loop as the env runs it — the drive's discrete PID
at the sensor period, the plant discretized with a zero-order hold, the controller's
derivative filter and the action held over ``frame_skip`` samples — for eigenvalue checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import control
import numpy as np
from numpy.typing import NDArray

from flexarm_env import dynamics
from flexarm_env.params import LinkParams, MotorParams, check_mass

Array = NDArray[np.float64]
METHODS = ("place", "lqr")


@dataclass(frozen=True)
class DesignParams:
    """How the tip-loop gains are designed at one payload.

    Parameters
    ----------
    zeta : float
        Closed-loop damping ratio of the tip mode (``method="place"``), in (0, 1].
    ratio : float
        Closed-loop tip frequency over the open-loop one (``method="place"``), > 0.
    theta : float
        Arm angle (rad) at which the plant is linearized; 0 is horizontal, where the
        gravity torque is largest and its stiffness term ``m g l sin θ`` vanishes.
    method : str
        ``"place"`` (pole placement) or ``"lqr"``.
    q_angle : float
        LQR weight on the tip-angle error (1/rad²).
    q_rate : float
        LQR weight on the tip-rate error (s²/rad²).
    r_offset : float
        LQR weight on the command offset (1/rad²).
    """

    zeta: float = 0.7
    ratio: float = 1.0
    theta: float = 0.0
    method: str = "place"
    q_angle: float = 1.0
    q_rate: float = 1e-3
    r_offset: float = 1.0

    def __post_init__(self) -> None:
        for name in ("zeta", "ratio", "theta", "q_angle", "q_rate", "r_offset"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"DesignParams.{name} must be finite, got {value!r}")
        if not 0 < self.zeta <= 1:
            raise ValueError(f"DesignParams.zeta must be in (0, 1], got {self.zeta!r}")
        if self.ratio <= 0:
            raise ValueError(f"DesignParams.ratio must be > 0, got {self.ratio!r}")
        if self.method not in METHODS:
            raise ValueError(f"DesignParams.method must be one of {METHODS}, got {self.method!r}")
        if self.q_angle < 0 or self.q_rate < 0 or self.r_offset <= 0:
            raise ValueError(
                f"DesignParams needs q_angle, q_rate >= 0 and r_offset > 0, got "
                f"{self.q_angle!r}, {self.q_rate!r}, {self.r_offset!r}"
            )


def tip_model(
    mass: float, link: LinkParams | None = None, motor: MotorParams | None = None, theta: float = 0.0
) -> tuple[Array, Array]:
    """Tip subsystem ``(A_t, B_t)`` with the motor angle as input, from :func:`dynamics.linearize`.

    Parameters
    ----------
    mass : float
        Tip payload (kg).
    link, motor : LinkParams, MotorParams
        Plant parameters (defaults: Table 1 and the documented motor).
    theta : float
        Linearization angle (rad), arm at rest there.

    Returns
    -------
    A_t : ndarray, shape (2, 2)
        ``∂[θt', θt'']/∂[θt, θt']`` (1/s, 1/s²).
    B_t : ndarray, shape (2, 1)
        ``∂[θt', θt'']/∂θm`` (1/s²).
    """
    m = check_mass(mass)
    link = link or LinkParams()
    motor = motor or MotorParams()
    state = dynamics.equilibrium_state(theta, m, link)
    a, _ = dynamics.linearize(state, m, 0.0, link, motor)
    return a[2:, 2:].copy(), a[2:, 0:1].copy()


def design_gain(
    mass: float,
    params: DesignParams | None = None,
    link: LinkParams | None = None,
    motor: MotorParams | None = None,
) -> Array:
    """Tip-loop state-feedback gain ``K`` (shape (2,)) at payload ``mass`` (kg).

    The command offset is ``δ = −K · [θt − θt_ref, θt' − θt_ref']`` (rad), ``K`` in
    ``[rad/rad, rad·s/rad]``.
    """
    params = params or DesignParams()
    a, b = tip_model(mass, link, motor, params.theta)
    if params.method == "place":
        w0 = math.sqrt(-a[1, 0])
        wn = params.ratio * w0
        if params.zeta < 1:
            wd = wn * math.sqrt(1 - params.zeta**2)
            poles = [complex(-params.zeta * wn, wd), complex(-params.zeta * wn, -wd)]
        else:  # critically damped: two distinct real poles close to -wn keep place() well posed
            poles = [-wn * 0.999, -wn * 1.001]
        k = control.place(a, b, poles)
    else:
        q = np.diag([params.q_angle, params.q_rate])
        k, _, _ = control.lqr(a, b, q, np.array([[params.r_offset]]))
    return np.asarray(k, dtype=float).reshape(2)


# --------------------------------------------------------------------------- closed loop
def closed_loop_matrix(
    plant_mass: float,
    gain: Array,
    control_dt: float,
    rate_tau: float,
    link: LinkParams | None = None,
    motor: MotorParams | None = None,
    sample_dt: float = 1e-3,
    theta: float = 0.0,
    motor_rate: float = 0.0,
) -> Array:
    """Discrete closed-loop matrix over one control period, linearized, as the env runs it.

    State ``[θm, θm', θt, θt', z, y_prev, r]``: the plant, the drive's error integral ``z``
    (rad·s), and the controller's previous tip estimate ``y_prev`` and filtered tip rate
    ``r`` (see :class:`controllers.two_loop.TwoLoopController`). The drive's PID runs every
    ``sample_dt`` on the held command ``θref + δ``; the plant is ZOH-discretized over
    ``sample_dt``; the controller samples ``θt_e = θm − Γ/c`` every ``control_dt`` and holds
    ``δ = −K [θt_e, r]`` for ``control_dt / sample_dt`` samples.

    Parameters
    ----------
    plant_mass : float
        True payload of the plant (kg); ``gain`` may be designed for another.
    gain : array_like, shape (2,)
        Tip-loop gain ``K``.
    control_dt, sample_dt : float
        Control period and sensor/drive period (s); ``control_dt`` a whole multiple.
    rate_tau : float
        Time constant (s) of the controller's first-order filter on the tip rate.
    theta, motor_rate : float
        Operating point: arm angle (rad) and motor rate (rad/s), which sets the slope of the
        regularised Coulomb friction.

    Returns
    -------
    ndarray, shape (7, 7)
    """
    m = check_mass(plant_mass, "plant_mass")
    link = link or LinkParams()
    motor = motor or MotorParams()
    skip = round(control_dt / sample_dt)
    if skip < 1 or abs(skip * sample_dt - control_dt) > 1e-9 * control_dt:
        raise ValueError(f"control_dt must be a whole multiple of sample_dt={sample_dt!r}, got {control_dt!r}")
    k = np.asarray(gain, float).reshape(2)
    state = dynamics.equilibrium_state(theta, m, link)
    state[1] = motor_rate
    # One sample of drive + plant on s = [x(4), z] with the command offset δ as input: the drive's
    # loop with a zero command (dynamics.servo_loop_matrix), and the command's own path,
    # u = Kp δ + …, z ← z + δ dt, through the same zero-order hold.
    s_a = dynamics.servo_loop_matrix(state, m, link, motor, sample_dt)
    _, gam = dynamics.zoh(*dynamics.linearize(state, m, 0.0, link, motor), sample_dt)
    s_b = np.zeros((5, 1))
    s_b[:4, 0] = gam[:, 0] * motor.kp
    s_b[4, 0] = sample_dt
    # Held over `skip` samples.
    p = np.linalg.matrix_power(s_a, skip)
    q = sum((np.linalg.matrix_power(s_a, j) for j in range(skip)), np.zeros((5, 5))) @ s_b
    # Controller: y = θt (θm − Γ/c is exactly θt, linearized); r' filtered backward difference.
    alpha = control_dt / (rate_tau + control_dt)
    c_y = np.array([0.0, 0.0, 1.0, 0.0, 0.0])
    full = np.zeros((7, 7))
    # δ_k = −k0 y_k − k1 r_k with r_k = (1−α) r_{k−1} + α (y_k − y_{k−1})/dt, evaluated from the
    # state at k; we write everything in terms of [s_k, y_{k−1}, r_{k−1}].
    # r_k = (1−α) r_prev + (α/dt)(c_y s − y_prev)
    r_s = (alpha / control_dt) * c_y
    r_yp = -alpha / control_dt
    r_rp = 1.0 - alpha
    d_s = -k[0] * c_y - k[1] * r_s
    d_yp = -k[1] * r_yp
    d_rp = -k[1] * r_rp
    full[:5, :5] = p + q @ d_s[None, :]
    full[:5, 5] = q[:, 0] * d_yp
    full[:5, 6] = q[:, 0] * d_rp
    full[5, :5] = c_y  # y_prev ← y_k
    full[6, :5] = r_s  # r_prev ← r_k
    full[6, 5], full[6, 6] = r_yp, r_rp
    return full


def spectral_radius(matrix: Array) -> float:
    """Largest eigenvalue magnitude of ``matrix`` (< 1 means the discrete loop is stable)."""
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


# --------------------------------------------------------------------------- design on the tier's model
#: Candidate damping targets ``ζt`` (the rate gain ``2 ζt / ω1``) and roll-off ratios ``β`` (the rate
#: filter's corner ``β ω1``) that :func:`design_rate_schedule` chooses from.
RATE_TARGETS: tuple[float, ...] = (0.1, 0.12, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)
ROLL_OFFS: tuple[float, ...] = (6.0, 8.0, 10.0, 14.0)


@dataclass(frozen=True)
class RateLoop:
    """The tip loop designed on the tier's model at one payload: rate feedback, rolled off.

    ``δ = −K0 (θt_e − θt_ref) − K1 r``, with ``θt_e = θm − Γ/c`` (eq. 4, from the encoder and the
    gauge) and ``r`` its backward difference through ``stages`` first-order low-passes of time
    constant ``tau`` (s).

    Attributes
    ----------
    k0 : float
        Angle gain (rad/rad).
    k1 : float
        Rate gain (rad·s/rad).
    tau : float
        Time constant of each low-pass stage on the rate (s).
    stages : int
        Number of low-pass stages.
    """

    k0: float
    k1: float
    tau: float
    stages: int = 2

    @property
    def row(self) -> Array:
        """``[K0, K1, tau]``, a row of a :class:`~controllers.schedule.GainSchedule`."""
        return np.array([self.k0, self.k1, self.tau])


def tip_loop_system(loop: RateLoop, stiffness: float, dt: float) -> control.StateSpace:
    """The tip loop as a discrete system from ``[encoder, gauge]`` (rad, N·m) to ``u = −δ`` (rad).

    As :class:`controllers.two_loop.TwoLoopController` runs it every control period ``dt`` (s) on
    the observation's ``θm`` and ``Γ`` with the link's ``stiffness`` ``c`` (N·m/rad); the
    reference is left out (a deviation model). States: the previous tip estimate and the filter
    stages.
    """
    alpha = dt / (loop.tau + dt)
    n = 1 + loop.stages
    tip = np.array([1.0, -1.0 / stiffness])  # θt_e = θm − Γ/c
    a = np.zeros((n, n))
    b = np.zeros((n, 2))
    b[0] = tip  # y_prev ← y
    a[1, 1], a[1, 0], b[1] = 1.0 - alpha, -alpha / dt, (alpha / dt) * tip  # r1 ← r1 + α((y − y_prev)/dt − r1)
    for k in range(2, n):  # rk ← rk + α (r(k−1) − rk), with r(k−1) already updated
        a[k] = alpha * a[k - 1]
        a[k, k] += 1.0 - alpha
        b[k] = alpha * b[k - 1]
    c = loop.k1 * a[n - 1 : n]
    d = loop.k1 * b[n - 1 : n] + loop.k0 * tip[None, :]
    return control.ss(a, b, c, d, dt, inputs=["encoder", "gauge"], outputs=["u"])


@dataclass(frozen=True)
class LoopCheck:
    """Margins and damping of a tip loop on a design model, the loop broken at the offset.

    Attributes
    ----------
    gain_margin_db : float
        The smallest gain margin, either way, over every phase crossover (dB; ``inf`` without one).
    phase_margin : float
        The smallest phase margin, either way, over every gain crossover (degrees; ``inf`` without one).
    damping : float
        Damping ratio of the closed loop's first mode (the oscillatory pole nearest the open
        loop's first mode in frequency).
    stable : bool
        Every closed-loop pole strictly inside the unit circle.
    """

    gain_margin_db: float
    phase_margin: float
    damping: float
    stable: bool

    def meets(self, gain_margin_db: float, phase_margin: float, damping: float) -> bool:
        """True if stable with at least these margins (dB, degrees) and first-mode damping."""
        return (
            self.stable
            and self.gain_margin_db >= gain_margin_db
            and self.phase_margin >= phase_margin
            and self.damping >= damping
        )


def _plant_io(model: Any) -> tuple[Array, Array, Array]:
    """The design model's ``(A, B, C)`` from the offset to ``[encoder, gauge]`` (its ``D`` is zero)."""
    from flexarm_env.linearization import OUTPUTS

    lin = model.linear
    rows = [OUTPUTS.index("encoder"), OUTPUTS.index("gauge")]
    return lin.a, lin.b, lin.c[rows]


def _loop_matrices(model: Any, loop: RateLoop, stiffness: float) -> tuple[Array, Array, Array]:
    """``(A, B, C)`` of ``L = K P`` (offset in, ``u = −δ`` out; ``D = 0``): the plant, then the tip loop."""
    ap, bp, cp = _plant_io(model)
    k = tip_loop_system(loop, stiffness, model.dt)
    ak, bk, ck, dk = (np.asarray(m, dtype=float) for m in (k.A, k.B, k.C, k.D))
    n, q = len(ap), len(ak)
    a = np.zeros((n + q, n + q))
    a[:n, :n] = ap
    a[n:, :n] = bk @ cp
    a[n:, n:] = ak
    b = np.concatenate([bp, np.zeros((q, 1))])
    c = np.concatenate([dk @ cp, ck], axis=1)
    return a, b, c


def loop_transfer(model: Any, loop: RateLoop, stiffness: float) -> control.StateSpace:
    """``L = K P``: the loop broken at the offset (negative feedback, ``δ = −u``), SISO, discrete.

    Parameters
    ----------
    model : controllers.design_model.DesignModel
        The plant.
    loop : RateLoop
        The tip loop.
    stiffness : float
        ``c`` of the tip estimate the controller uses (N·m/rad).
    """
    a, b, c = _loop_matrices(model, loop, stiffness)
    return control.ss(a, b, c, np.zeros((1, 1)), model.dt, inputs=["offset"], outputs=["u"])


class LoopChecker:
    """Margins at every crossover and the first mode's damping of tip loops closed on one design model.

    The margins are the distances, at every crossover on a log grid from ``ω1/100`` to just below
    Nyquist (``points`` frequencies, crossings interpolated), to the critical point: ``180° − |∠L|``
    where ``|L| = 1`` and ``|20 log10 |L||`` where ``∠L = 180°``, with ``L = K P`` the loop broken
    at the offset. They are the values ``control.stability_margins(L, returnall=True)`` lists
    (tested), each taken either way and minimized over the crossovers. The plant's response is
    computed once; each loop adds its own small one.

    Parameters
    ----------
    model : controllers.design_model.DesignModel
        The plant.
    stiffness : float
        ``c`` of the tip estimate the controllers use (N·m/rad).
    points : int
        Frequencies of the grid.
    """

    def __init__(self, model: Any, stiffness: float, points: int = 2000) -> None:
        self.model, self.stiffness = model, float(stiffness)
        ap, bp, cp = _plant_io(model)
        self.first_mode = model.first_mode()[0]
        self.omega = np.geomspace(self.first_mode / 100.0, 0.999 * math.pi / model.dt, points)
        self._z = np.exp(1j * self.omega * model.dt)
        x = np.linalg.solve(self._z[:, None, None] * np.eye(len(ap)) - ap, np.broadcast_to(bp, (points,) + bp.shape))
        self.plant_response = (cp @ x)[:, :, 0]  # (points, 2): encoder, gauge per rad of offset

    def __call__(self, loop: RateLoop) -> LoopCheck:
        """The margins and first-mode damping of ``loop``."""
        k = tip_loop_system(loop, self.stiffness, self.model.dt)
        ak, bk, ck, dk = (np.asarray(m, dtype=float) for m in (k.A, k.B, k.C, k.D))
        xk = np.linalg.solve(
            self._z[:, None, None] * np.eye(len(ak)) - ak, np.broadcast_to(bk, (len(self._z),) + bk.shape)
        )
        gain = (ck @ xk)[:, 0, :] + dk[0]  # (points, 2)
        values = np.sum(gain * self.plant_response, axis=1)
        a, b, c = _loop_matrices(self.model, loop, self.stiffness)
        return loop_check(values, np.linalg.eigvals(a - b @ c), self.first_mode, self.model.dt)


def loop_check(values: NDArray[Any], poles: NDArray[Any], first_mode: float, dt: float) -> LoopCheck:
    """:class:`LoopCheck` of a loop from its response and its closed-loop poles.

    Parameters
    ----------
    values : ndarray of complex
        ``L(e^{jωdt})`` on an increasing grid of frequencies (the loop broken at the offset,
        negative feedback).
    poles : ndarray of complex
        The closed loop's poles (discrete).
    first_mode : float
        The open loop's first-mode frequency (rad/s): the damping is of the closed-loop pole
        nearest it in log-frequency.
    dt : float
        Control period (s).
    """
    magnitude = np.abs(values)
    phase_margins = []
    above = magnitude >= 1.0
    for i in np.flatnonzero(above[1:] != above[:-1]):
        f = math.log(magnitude[i]) / (math.log(magnitude[i]) - math.log(magnitude[i + 1]))
        value = values[i] + f * (values[i + 1] - values[i])
        phase_margins.append(180.0 - abs(math.degrees(np.angle(value))))
    gain_margins = []
    imag = values.imag
    for i in np.flatnonzero(np.sign(imag[1:]) != np.sign(imag[:-1])):
        f = imag[i] / (imag[i] - imag[i + 1])
        value = values[i] + f * (values[i + 1] - values[i])
        if value.real < 0:
            gain_margins.append(abs(20.0 * math.log10(abs(value.real))))
    stable = bool(np.max(np.abs(poles)) < 1.0)
    s = np.log(poles[(np.abs(poles) > 0) & (poles.imag > 1e-12)]) / dt
    nearest = s[np.argmin(np.abs(np.log(np.abs(s) / first_mode)))] if s.size else complex(0.0, 1.0)
    return LoopCheck(
        gain_margin_db=min(gain_margins, default=math.inf),
        phase_margin=min(phase_margins, default=math.inf),
        damping=float(-nearest.real / abs(nearest)),
        stable=stable,
    )


def check_loop(model: Any, loop: RateLoop, stiffness: float, points: int = 2000) -> LoopCheck:
    """:class:`LoopChecker` of ``model`` applied to one ``loop``."""
    return LoopChecker(model, stiffness, points)(loop)


@dataclass(frozen=True)
class LoopRequirements:
    """What a tip loop designed on the tier's model must meet, with the loop broken at the offset.

    Parameters
    ----------
    gain_margin_db : float
        Least gain margin, either way (dB).
    phase_margin : float
        Least phase margin, either way (degrees).
    damping : float
        Least damping ratio of the closed loop's first mode.
    """

    gain_margin_db: float = 6.0
    phase_margin: float = 35.0
    damping: float = 0.1

    def __post_init__(self) -> None:
        for name in ("gain_margin_db", "phase_margin", "damping"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"LoopRequirements.{name} must be a finite number >= 0, got {value!r}")
        if self.phase_margin >= 90 or self.damping >= 1:
            raise ValueError(
                "LoopRequirements needs phase_margin < 90° and damping < 1, got "
                f"{self.phase_margin!r}, {self.damping!r}"
            )


#: The requirements a design aims at on its grid: above the checked ones, so that the loops
#: between grid points and held beyond its ends (0.4 and 5.5 kg) still meet them.
DESIGN_TARGETS = LoopRequirements(gain_margin_db=6.5, phase_margin=37.0, damping=0.105)


def rate_loop(first_mode: float, target: float, roll_off: float, stages: int = 2) -> RateLoop:
    """Rate feedback that would damp a mode at ``first_mode`` (rad/s) to ``target`` through an ideal drive.

    With the motor following the offset and the tip ``θt'' = ω1² (θm − θt)``, the offset
    ``δ = −K1 θt'`` adds ``2 ζ ω1 = K1 ω1²``: ``K1 = 2 target / ω1``. The rate is rolled off by
    ``stages`` low-passes at ``roll_off · ω1`` (``tau = 1 / (roll_off ω1)``), above the first mode
    and below the beam's higher modes and the gear's.
    """
    return RateLoop(0.0, 2.0 * target / first_mode, 1.0 / (roll_off * first_mode), stages)


def design_rate_schedule(
    config: Any,
    grid: tuple[float, ...],
    theta: float = 0.0,
    targets: LoopRequirements = DESIGN_TARGETS,
    span: tuple[float, float] = (0.4, 5.5),
) -> tuple[RateLoop, ...]:
    """The tip loops of a gain schedule over ``grid`` (kg), designed on ``config``'s own model.

    One rule for the whole grid, :func:`rate_loop` on the design model's first mode at each
    payload: the damping target and the roll-off of :data:`RATE_TARGETS` × :data:`ROLL_OFFS`
    whose loops meet ``targets`` at every grid payload, and with the end loops held at the ends of
    ``span``, with the largest least first-mode damping. A rule scales with the first mode, so the
    loops between grid points, interpolated, follow it.

    Parameters
    ----------
    config : EnvConfig
        The tier (servo drive, ``motor_position``).
    grid : tuple of float
        Payloads (kg), increasing.
    theta : float
        Pose (rad) of the design models.
    targets : LoopRequirements
        What each loop must meet on its model.
    span : tuple of float
        Payloads (kg) below and above the grid where the end loops must still meet ``targets``.

    Returns
    -------
    tuple of RateLoop
        One per grid payload.

    Raises
    ------
    ValueError
        If no candidate meets ``targets`` everywhere.
    """
    from controllers.design_model import design_model

    points = [(m, m) for m in grid]
    if span[0] < grid[0]:
        points.insert(0, (span[0], grid[0]))
    if span[1] > grid[-1]:
        points.append((span[1], grid[-1]))
    modes = {m: design_model(config, m, theta).first_mode()[0] for m in grid}
    checkers = [
        (LoopChecker(design_model(config, plant, theta), config.link.stiffness, 1200), design)
        for plant, design in points
    ]
    # The payloads that fail first: the grid's ends, then the rest.
    order = sorted(range(len(checkers)), key=lambda i: min(i, len(checkers) - 1 - i))
    best: tuple[float, float, float] | None = None
    for roll_off in ROLL_OFFS:
        for target in RATE_TARGETS:
            worst, robust = math.inf, True
            for i in order:
                checker, design = checkers[i]
                result = checker(rate_loop(modes[design], target, roll_off))
                robust = result.meets(targets.gain_margin_db, targets.phase_margin, 0.0)
                if not robust:
                    break
                worst = min(worst, result.damping)
            if not robust:
                break  # more rate gain only lowers the margins
            if worst >= targets.damping and (best is None or worst > best[0]):
                best = (worst, target, roll_off)
    if best is None:
        raise ValueError(
            f"no rate loop of the candidates meets {targets} on every payload of {grid[0]}–{grid[-1]} kg "
            f"for preset {config.preset!r} at the control period {config.dt!r} s (frame_skip {config.frame_skip}); "
            "a shorter period, or TwoLoopParams(model_design=False) for the paper's design"
        )
    _, target, roll_off = best
    return tuple(rate_loop(modes[m], target, roll_off) for m in grid)
