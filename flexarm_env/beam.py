"""The rig's link: an Euler–Bernoulli beam with its own mass, carrying the tip payload under gravity.

The paper's eq. (1) takes the beam as massless. Here the beam of length ``l``, flexural rigidity
``EI = c l / 3`` (eq. 2, so that ``c`` keeps its meaning) and mass ``Mb`` (uniform) carries a point
payload ``M`` at its tip and is clamped to a hub at the link-base angle ``θb``. Angles are from
the horizontal, positive upward; ``ξ = x / l`` runs along the beam.

Assumed modes (a Craig–Bampton basis)
-------------------------------------
The transverse deflection is ``w(ξ) = l [φ1(ξ) (θt − θb) + Σ_{i≥2} φi(ξ) ri]``:

- ``φ1 = (3ξ² − ξ³)/2``, the static shape under a tip load, with ``φ1(1) = 1``: its coordinate
  ``θt − θb`` is the tip's deflection angle, so ``θt`` is the tip angle of eq. (1);
- ``φi``, ``i = 2 … n``, the clamped–pinned modes of the beam (``φ(0) = φ'(0) = φ(1) = φ''(1) = 0``,
  ``tan λi = tanh λi``, ``∫φi² dξ = 1``). They leave the tip in place, and ``∫φ1'' φi'' dξ = 0``,
  so they are stiffness-orthogonal to ``φ1``; they move only through the beam's own mass.

With ``Mb → 0`` the modes ``i ≥ 2`` carry no mass and no load and stay at rest, and the model is
eq. (1) exactly (the plant then uses :mod:`flexarm_env.dynamics`). The first two frequencies of
the clamped beam converge to the roots of
``1 + cos λ cosh λ + (M/Mb) λ (cos λ sinh λ − sin λ cosh λ) = 0`` (``ω = λ² sqrt(EI/(Mb l³))``)
to 0.01 % with three modes (tested).

Energy (generalized coordinates ``y = [θb, θt, r2 … rn]``)
--------------------------------------------------------
- kinetic: ``T = ½ ẏᵀ M ẏ``, ``M = Mb l² ∫ a aᵀ dξ + M l² e_t e_tᵀ + J_b e_b e_bᵀ`` with
  ``a = [ξ − φ1, φ1, φ2 … φn]`` (a beam point's transverse velocity over ``l``; the tip mass moves
  on the circle of radius ``l`` at ``θt``, as in eq. 1) and ``J_b`` the inertia on the base;
- elastic: ``½ c (θt − θb)² + ½ Σ ki ri²``, ``ki = (EI/l) λi⁴``;
- gravity: ``M g l sin θt + Mb g l (½ sin θb + cos θb w̄)``, ``w̄ = ∫ w/l dξ = ⅜ (θt − θb) + Σ γi ri``;
- damping: the paper's ``ν θt'`` on the tip, and ``di ri'`` on the higher modes
  (``di = 2 ζ sqrt(ki Mb l²)``, ``ζ = LinkParams.mode_damping``).

``M`` is constant for a given payload, so the equations are ``M ÿ = Q(y, ẏ)``.

The strain gauge measures the base bending moment ``Γ = −EI w''(0)``:
``Γ = c (θb − θt) − (c/3) Σ φi''(0) ri``, which is eq. (3) for the massless beam.

Gear backlash
-------------
With ``MotorParams.backlash = 2b > 0`` the motor (``θm``, inertia ``J``) drives the hub (``θb``,
inertia ``J_b = hub_inertia``) through teeth that touch only outside the dead zone
``|θm − θb| <= b``: ``τg = s max(0, kg (|δ| − b) + dg s δ')`` for ``|δ| > b`` (``δ = θm − θb``,
``s = sign δ``), else 0; the contact never pulls. Without damping it is the conservative force of
the potential ``½ kg (|δ| − b)²``. Without backlash the hub is the motor (``J_b = J + hub_inertia``).

State layout
------------
Components ``[θm, θm', θt, θt', (θb, θb',) r2, r2', …]``: the first four mean what they mean for
the massless beam; ``θb`` is present only with backlash (else ``θb = θm``). Every function here
takes and returns a tuple of components (floats or arrays of one shape) or a stacked array
``(n_state, N)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from flexarm_env import elementary
from flexarm_env.params import LinkParams, MotorParams

Array = NDArray[np.float64]
Index = NDArray[np.int64]
#: Gauss–Legendre nodes for the shape-function integrals (exact for the polynomials, ~1e-15 for the modes).
_QUADRATURE_NODES = 96


# --------------------------------------------------------------------------- shape functions
def clamped_pinned_roots(count: int) -> Array:
    """The first ``count`` roots of ``tan λ = tanh λ`` (3.9266, 7.0686, …), dimensionless."""

    def f(lam: float) -> float:  # sin λ − cos λ tanh λ: the equation over cosh λ, without overflow
        return math.sin(lam) - math.cos(lam) * math.tanh(lam)

    return np.array([brentq(f, (k + 0.25) * math.pi - 0.5, (k + 0.25) * math.pi + 0.5) for k in range(1, count + 1)])


def clamped_pinned_mode(lam: float, xi: Array, derivative: int = 0) -> Array:
    """Unnormalised clamped–pinned mode ``φ(ξ)`` (``derivative=0``) or ``φ''(ξ)`` (``2``) for root ``λ``.

    ``φ = (cosh λξ − σ sinh λξ) − (cos λξ − σ sin λξ)``, ``σ = (cosh λ − cos λ)/(sinh λ − sin λ)``,
    with ``cosh a − σ sinh a = ½ [(1 − σ) eᵃ + (1 + σ) e⁻ᵃ]`` evaluated without cancellation.
    """
    a = lam * np.asarray(xi, dtype=float)
    sinh_minus_sin = math.sinh(lam) - math.sin(lam)
    one_minus_sigma = (-math.exp(-lam) - math.sin(lam) + math.cos(lam)) / sinh_minus_sin
    sigma = 1.0 - one_minus_sigma
    hyperbolic = 0.5 * (one_minus_sigma * np.exp(a) + (1.0 + sigma) * np.exp(-a))
    trigonometric = np.cos(a) - sigma * np.sin(a)
    if derivative == 0:
        return hyperbolic - trigonometric
    if derivative == 2:
        return lam**2 * (hyperbolic + trigonometric)
    raise ValueError(f"derivative must be 0 or 2, got {derivative!r}")


@dataclass(frozen=True)
class ModeShapes:
    """Integrals of the assumed modes over ``ξ ∈ [0, 1]`` (dimensionless), for ``n`` modes.

    Attributes
    ----------
    roots : ndarray, shape (n - 1,)
        ``λi`` of the clamped–pinned modes ``i = 2 … n``.
    kinetic : ndarray, shape (n + 1, n + 1)
        ``∫ a aᵀ dξ``, ``a = [ξ − φ1, φ1, φ2 … φn]`` (the coordinates ``θb, θt, r2 … rn``).
    mean : ndarray, shape (n,)
        ``γi = ∫ φi dξ`` (``γ1 = 3/8``).
    base_curvature : ndarray, shape (n,)
        ``φi''(0)`` (``φ1''(0) = 3``).
    bending : ndarray, shape (n - 1,)
        ``∫ φi''² dξ = λi⁴`` of the higher modes.
    """

    roots: Array
    kinetic: Array
    mean: Array
    base_curvature: Array
    bending: Array


@lru_cache(maxsize=16)
def mode_shapes(n: int) -> ModeShapes:
    """The integrals of :class:`ModeShapes` for ``n`` assumed modes, by Gauss–Legendre quadrature."""
    if int(n) != n or n < 1:
        raise ValueError(f"n must be a whole number >= 1, got {n!r}")
    nodes, weights = np.polynomial.legendre.leggauss(_QUADRATURE_NODES)
    xi, w = 0.5 * (nodes + 1.0), 0.5 * weights
    roots = clamped_pinned_roots(n - 1)
    phis, base = [(3 * xi**2 - xi**3) / 2], [3.0]
    for lam in roots:
        shape = clamped_pinned_mode(float(lam), xi)
        norm = math.sqrt(float(np.sum(w * shape * shape)))
        phis.append(shape / norm)
        base.append(float(clamped_pinned_mode(float(lam), np.zeros(1), 2)[0]) / norm)
    phi = np.array(phis)
    a = np.vstack([xi - phi[0], phi])
    kinetic = (a * w) @ a.T
    out = ModeShapes(
        roots=roots, kinetic=kinetic, mean=phi @ w, base_curvature=np.array(base), bending=np.asarray(roots, float) ** 4
    )
    for value in (out.roots, out.kinetic, out.mean, out.base_curvature, out.bending):
        value.flags.writeable = False
    return out


# --------------------------------------------------------------------------- the plant's constants
@dataclass(frozen=True)
class BeamModel:
    """The constants of the beam-and-gear plant for one link and one motor.

    Parameters
    ----------
    link : LinkParams
        With ``beam_mass > 0`` the beam has ``n_modes`` assumed modes; with 0 only the first.
    motor : MotorParams
        Its ``backlash`` adds the hub as a degree of freedom; ``inertia`` (J) is the motor's and
        ``hub_inertia`` the link side's.
    """

    link: LinkParams
    motor: MotorParams
    n_modes: int = field(init=False)
    backlash: bool = field(init=False)
    base_mass: Array = field(init=False, repr=False)
    mode_stiffness: Array = field(init=False, repr=False)
    mode_damping: Array = field(init=False, repr=False)
    mean: Array = field(init=False, repr=False)
    base_curvature: Array = field(init=False, repr=False)
    inertia_rows: Array = field(init=False, repr=False)
    stiffness_matrix: Array = field(init=False, repr=False)
    damping_vector: Array = field(init=False, repr=False)
    gravity_vector: Array = field(init=False, repr=False)
    mean_vector: Array = field(init=False, repr=False)
    link_positions: Index | None = field(init=False, repr=False)
    acceleration_rows: Index = field(init=False, repr=False)

    def __post_init__(self) -> None:
        link, motor = self.link, self.motor
        n = int(link.n_modes) if link.beam_mass > 0 else 1
        backlash = motor.backlash > 0
        shapes = mode_shapes(n)
        ml2 = link.beam_mass * link.length**2
        mass = ml2 * shapes.kinetic
        mass[0, 0] += motor.hub_inertia + (0.0 if backlash else motor.inertia)
        if mass[0, 0] <= 0:
            raise ValueError(
                "with gear backlash the hub needs inertia: MotorParams.hub_inertia or LinkParams.beam_mass must be > 0"
            )
        k = link.stiffness / 3.0 * shapes.bending  # (EI/l) λ⁴ with EI/l = c/3
        d = 2.0 * link.mode_damping * np.sqrt(k * ml2)
        dofs = n + 1
        stiffness = np.zeros((dofs, dofs))  # of ½ c (θt − θb)² + ½ Σ ki ri² over [θb, θt, r…]
        stiffness[:2, :2] = link.stiffness * np.array([[1.0, -1.0], [-1.0, 1.0]])
        stiffness[2:, 2:] = np.diag(k)
        damping = np.concatenate([[0.0, link.damping], d])  # ν θt' on the tip, di ri' on the modes
        g1 = shapes.mean[0]
        gravity = np.concatenate([[0.5 - g1, g1], shapes.mean[1:]])  # cos θb terms of ∂V/∂y over Mb g l
        mean = np.concatenate([[-g1, g1], shapes.mean[1:]])  # w̄ = mean · y
        positions = None if not backlash else np.concatenate([[2, 1], np.arange(3, dofs + 1)])  # y in x[0::2]
        rows = 2 * (np.arange(dofs) if positions is None else positions) + 1  # ÿ in dx
        for name, value in (
            ("stiffness_matrix", stiffness),
            ("damping_vector", damping),
            ("gravity_vector", gravity),
            ("mean_vector", mean),
            ("link_positions", positions),
            ("acceleration_rows", rows),
            ("n_modes", n),
            ("backlash", backlash),
            ("base_mass", mass),
            ("mode_stiffness", k),
            ("mode_damping", d),
            ("mean", shapes.mean),
            ("base_curvature", shapes.base_curvature),
            ("inertia_rows", shapes.kinetic[0] + shapes.kinetic[1]),
        ):
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
            object.__setattr__(self, name, value)

    @property
    def dofs(self) -> int:
        """Link degrees of freedom ``[θb, θt, r2 … rn]``."""
        return self.n_modes + 1

    @property
    def n_state(self) -> int:
        """Number of state components ``[θm, θm', θt, θt', (θb, θb',) r2, r2', …]``."""
        return 2 * (self.n_modes + 1) + (2 if self.backlash else 0)

    @property
    def base_index(self) -> int:
        """Component of ``θb`` (0, the motor's, without backlash)."""
        return 4 if self.backlash else 0

    @property
    def mode_index(self) -> int:
        """Component of ``r2`` (the higher modes' angles follow every second component)."""
        return 6 if self.backlash else 4

    def mass_matrix(self, tip_mass: Any) -> Array:
        """``M`` of the link coordinates ``[θb, θt, r…]`` (kg·m²), shape (D, D) or (D, D, N) for N tip masses."""
        m = np.asarray(tip_mass, dtype=float)
        out = np.multiply.outer(self.base_mass, np.ones(m.shape))
        out[1, 1] = out[1, 1] + m * self.link.length**2
        return out

    def inverse_mass(self, tip_mass: Any, base_prescribed: bool = False) -> Array:
        """``M⁻¹`` (D, D[, N]); with ``base_prescribed`` the inverse of the free block without ``θb``."""
        mass = self.mass_matrix(tip_mass)
        if base_prescribed:
            mass = mass[1:, 1:]
        if mass.ndim == 2:
            return np.asarray(np.linalg.inv(mass), dtype=np.float64)
        return np.ascontiguousarray(np.moveaxis(np.linalg.inv(np.moveaxis(mass, -1, 0)), 0, -1), dtype=np.float64)


# --------------------------------------------------------------------------- equations of motion
def gear_torque(delta: Any, delta_rate: Any, motor: MotorParams) -> Any:
    """Torque of the gear teeth on the hub (N·m) at deflection ``δ = θm − θb`` (rad) and its rate (rad/s)."""
    b = 0.5 * motor.backlash
    s = np.sign(delta)
    penetration = np.abs(delta) - b
    force = motor.gear_stiffness * penetration + motor.gear_damping * s * delta_rate
    return s * np.maximum(force, 0.0) * (penetration > 0)


def curvature_torque(model: BeamModel, x: Any) -> Any:
    """Base bending moment from the modes' curvature, ``−EI w''(0) = c (θb − θt) − (c/3) Σ φi''(0) ri`` (N·m).

    Equal to :func:`gauge_torque` in the limit of many modes; with few it converges slowly (the
    beam's own weight, a quartic deflection, is not in the span of three modes), so the gauge
    uses the force summation instead. Kept for the tests.
    """
    c = model.link.stiffness
    gamma = c * (x[model.base_index] - x[2])
    for k in range(model.n_modes - 1):
        gamma = gamma - (c / 3.0) * model.base_curvature[k + 1] * x[model.mode_index + 2 * k]
    return gamma


def gauge_torque(model: BeamModel, x: Array, dx: Array, tip_mass: Any) -> Any:
    """Base bending moment ``Γ`` (N·m), what the strain gauge measures, by force summation.

    The torque the hub passes to the beam: the rate of change of the beam's and payload's angular
    momentum about the axis plus the moment of their weight and the tip damping,
    ``Γ = (Mᵦ,b + Mᵦ,t) ÿ + M g l cos θt + Mb g l (½ cos θb − sin θb w̄) + ν θt'``, with ``Mᵦ`` the
    mass matrix without the hub and ``ÿ`` from ``dx`` (:func:`derivatives` at this state). It is
    eq. (3) for the massless beam, equals the curvature form in the limit of many modes, and at
    rest equals the exact static moment ``(M + Mb/2) g l cos θ`` to first order in the deflection.
    """
    link = model.link
    ml2 = link.beam_mass * link.length**2
    rows = model.inertia_rows  # (Mᵦ,b + Mᵦ,t) / (Mb l²) without the tip mass
    acc = [dx[model.base_index + 1], dx[3]] + [dx[model.mode_index + 2 * k + 1] for k in range(model.n_modes - 1)]
    theta_b, theta_t = x[model.base_index], x[2]
    gamma = tip_mass * link.length**2 * acc[1] + tip_mass * link.gravity * link.length * elementary.cos(theta_t)
    gamma = gamma + link.damping * x[3]
    if ml2:
        inertial = rows[0] * acc[0]
        for k in range(1, len(acc)):
            inertial = inertial + rows[k] * acc[k]
        w_bar = model.mean[0] * (theta_t - theta_b)
        for k in range(model.n_modes - 1):
            w_bar = w_bar + model.mean[k + 1] * x[model.mode_index + 2 * k]
        sin_b, cos_b = elementary.sincos(theta_b)
        weight = 0.5 * cos_b - sin_b * w_bar
        gamma = gamma + ml2 * inertial + link.beam_mass * link.gravity * link.length * weight
    return gamma


def _link_forces(model: BeamModel, x: Any, tip_mass: Any, theta_b: Any = None) -> Array:
    """Generalized forces ``Q`` (D, ...) on ``[θb, θt, r…]`` from the beam, gravity and damping (no motor, no gear).

    ``theta_b`` overrides the state's base angle (rad), for a prescribed base. Written with the
    model's matrices (:attr:`BeamModel.stiffness_matrix` …) so that a batch takes a few numpy calls.
    """
    link = model.link
    p, v = x[0::2], x[1::2]
    y, rates = (p, v) if model.link_positions is None else (p[model.link_positions], v[model.link_positions])
    if theta_b is not None:
        y = np.array(y, dtype=float)
        y[0] = theta_b
    forces = -_stiffness_product(model, y) - model.damping_vector.reshape((-1,) + (1,) * (y.ndim - 1)) * rates
    forces[1] -= tip_mass * link.gravity * link.length * elementary.cos(y[1])
    mbgl = link.beam_mass * link.gravity * link.length
    if mbgl:
        sin_b, cos_b = elementary.sincos(y[0])
        forces -= (mbgl * model.gravity_vector).reshape((-1,) + (1,) * (y.ndim - 1)) * cos_b
        forces[0] += mbgl * sin_b * _mean_deflection(model, y)
    return forces


def _stiffness_product(model: BeamModel, y: Any) -> Array:
    """``K y`` (``K`` = :attr:`BeamModel.stiffness_matrix`), each row summed over ``K``'s nonzero entries in order.

    Not ``K @ y``: numpy hands that product to BLAS, which sums with fused multiply-adds for a
    batch and otherwise for one arm (gemv), so that a single env and a vector env differed in
    their last bits (1.5e-12 of the motor torque over a short pick-and-place), and the result
    depended on the BLAS build. The compiled kernel sums the same terms in the same order.
    """
    rows = []
    for r in range(model.dofs):
        row: Any = None
        for c in range(model.dofs):
            k = float(model.stiffness_matrix[r, c])
            if k != 0.0:
                row = k * y[c] if row is None else row + k * y[c]
        rows.append(np.zeros_like(y[0]) if row is None else row)
    return np.array(rows)


def _mean_deflection(model: BeamModel, y: Any) -> Any:
    """``w̄ = mean_vector · y``, summed term by term in order.

    Not ``mean_vector @ y``: numpy hands that product to BLAS (dgemv), whose summation order
    depends on the batch size and the BLAS build, so that an arm's trajectory would differ in its
    last bits between a single env and a vector env, and the compiled kernel could not follow it.
    """
    w = model.mean_vector[0] * y[0]
    for k in range(1, model.dofs):
        w = w + model.mean_vector[k] * y[k]
    return w


def _friction(theta_m_dot: Any, motor: MotorParams) -> Any:
    return motor.viscous * theta_m_dot + motor.coulomb * _tanh(theta_m_dot / motor.coulomb_velocity)


def _tanh(z: Any) -> Any:
    """``tanh z`` (:func:`flexarm_env.elementary.tanh`: from ``expm1``, within 3 ulp).

    Not ``np.tanh``: numpy's tanh is its own vectorized routine, which no other implementation
    reproduces. Through the gear's stiff contact an ulp of the friction grows to 1e-12 of the
    beam's mode rates, so the compiled kernel computes this same function, operation for operation.
    """
    return elementary.tanh(z)


def derivatives(
    model: BeamModel, x: Array, tip_mass: Any, inverse_mass: Array, torque: Any = None, path: Any = None
) -> Array:
    """Time derivative of a stacked state ``x`` (n_state, ...) of the beam-and-gear plant.

    Parameters
    ----------
    x : ndarray, shape (n_state,) or (n_state, N)
        State (module docstring's layout).
    tip_mass : float or ndarray, shape (N,)
        Tip payload ``M`` (kg).
    inverse_mass : ndarray, shape (D, D[, N])
        :meth:`BeamModel.inverse_mass` of ``tip_mass`` (the free block when the base is prescribed).
    torque : float or ndarray, optional
        Motor torque ``u`` (N·m), held; the motor is driven.
    path : tuple of (θm, θm', θm''), optional
        The motor prescribed instead (ideal motor): angle (rad), rate (rad/s), acceleration (rad/s²).
    """
    motor = model.motor
    base_prescribed = path is not None and not model.backlash
    forces = _link_forces(model, x, tip_mass, path[0] if base_prescribed else None)
    dx = np.empty_like(x)
    dx[0::2] = x[1::2]
    if path is None:
        friction = _friction(x[1], motor)
        if model.backlash:
            tau = gear_torque(x[0] - x[4], x[1] - x[5], motor)
            dx[1] = (torque - friction - tau) / motor.inertia
            forces[0] += tau
        else:
            forces[0] += torque - friction
    else:
        dx[0], dx[1] = path[1], path[2]
        if model.backlash:
            forces[0] += gear_torque(path[0] - x[4], path[1] - x[5], motor)
    if base_prescribed:  # the free coordinates [θt, r…], driven by the base's acceleration
        free = forces[1:] - model.base_mass[1:, 0].reshape((-1,) + (1,) * (forces.ndim - 1)) * path[2]
        dx[model.acceleration_rows[1:]] = _solve(inverse_mass, free)
        return dx
    dx[model.acceleration_rows] = _solve(inverse_mass, forces)
    return dx


def _solve(inverse_mass: Array, forces: Array) -> Any:
    """``M⁻¹ Q`` for forces of shape (D, ...); for a batch (``M⁻¹`` of shape (D, D, N)) each row summed in order.

    Not ``einsum``: its summation order for a batch of one differs from a larger batch's, so that a
    single env and a vector env differed in their last bits. The compiled kernel sums the same way.
    """
    if inverse_mass.ndim == 2:
        return inverse_mass @ forces
    rows = []
    for r in range(inverse_mass.shape[0]):
        row = inverse_mass[r, 0] * forces[0]
        for c in range(1, inverse_mass.shape[1]):
            row = row + inverse_mass[r, c] * forces[c]
        rows.append(row)
    return np.array(rows)


def rk4_step(
    model: BeamModel,
    x: Array,
    tip_mass: Any,
    inverse_mass: Array,
    dt: float,
    substeps: int = 1,
    torque: Any = None,
    stages: tuple[Array, Array, Array] | None = None,
    offset: Any = 0.0,
) -> Array:
    """Advance a stacked state by ``dt`` (s) in ``substeps`` classical RK4 steps.

    With ``torque`` the motor is driven by it (held over the sample). With ``stages`` the motor is
    prescribed: the motor angle, rate and acceleration at the stage times of every substep
    ``(s, s + h/2, s + h)``, then ``t + dt`` (``3 substeps + 1`` entries on the first axis, as
    :func:`flexarm_env.episode.stage_table` lays them out), the angle shifted by ``offset`` (rad);
    the motor components are set to the path at ``t + dt``.
    """
    h = dt / substeps
    for k in range(substeps):
        if stages is None:
            paths: tuple[Any, ...] = (None, None, None)
        else:
            j = 3 * k
            paths = tuple((stages[0][j + i] + offset, stages[1][j + i], stages[2][j + i]) for i in range(3))
        k1 = derivatives(model, x, tip_mass, inverse_mass, torque, paths[0])
        k2 = derivatives(model, x + (0.5 * h) * k1, tip_mass, inverse_mass, torque, paths[1])
        k3 = derivatives(model, x + (0.5 * h) * k2, tip_mass, inverse_mass, torque, paths[1])
        k4 = derivatives(model, x + h * k3, tip_mass, inverse_mass, torque, paths[2])
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if stages is not None:
        end = 3 * substeps
        x[0], x[1] = stages[0][end] + offset, stages[1][end]
    return x


def total_energy(model: BeamModel, x: Array, tip_mass: Any) -> Any:
    """Mechanical energy (J): kinetic, elastic, gravitational and, with backlash, the teeth's contact energy."""
    link, motor = model.link, model.motor
    rates = _link_rates(model, x)
    mass = model.mass_matrix(tip_mass)
    kinetic = 0.5 * np.einsum("i...,ij...,j...->...", rates, mass, rates)
    theta_b, theta_t = x[model.base_index], x[2]
    q1 = theta_t - theta_b
    elastic = 0.5 * link.stiffness * q1**2
    w_bar = model.mean[0] * q1
    for k in range(model.n_modes - 1):
        r = x[model.mode_index + 2 * k]
        elastic = elastic + 0.5 * model.mode_stiffness[k] * r**2
        w_bar = w_bar + model.mean[k + 1] * r
    gravity = tip_mass * link.gravity * link.length * np.sin(theta_t) + link.beam_mass * link.gravity * link.length * (
        0.5 * np.sin(theta_b) + np.cos(theta_b) * w_bar
    )
    energy = kinetic + elastic + gravity
    if model.backlash:
        penetration = np.maximum(np.abs(x[0] - x[4]) - 0.5 * motor.backlash, 0.0)
        energy = energy + 0.5 * motor.inertia * x[1] ** 2 + 0.5 * motor.gear_stiffness * penetration**2
    return energy


def _link_rates(model: BeamModel, x: Array) -> Array:
    """``ẏ = [θb', θt', r2' …]`` of a stacked state."""
    rows = [x[model.base_index + 1], x[3]] + [x[model.mode_index + 2 * k + 1] for k in range(model.n_modes - 1)]
    return np.array(rows)


def _set_link_rates(model: BeamModel, x: Array, rates: Array) -> Array:
    x = np.array(x, dtype=float)
    x[model.base_index + 1], x[3] = rates[0], rates[1]
    for k in range(model.n_modes - 1):
        x[model.mode_index + 2 * k + 1] = rates[k + 2]
    return x


def swap_payload(model: BeamModel, x: Array, old_mass: Any, new_mass: Any) -> Array:
    """Grasp or release (tip masses in kg). Returns a new state.

    Mass gained (an object taken at rest): the link's generalized momentum ``M ẏ`` is conserved,
    which is ``m₁ θt'₁ = m₂ θt'₂`` for the massless beam. Mass lost: the object takes its momentum
    along and no rate jumps (as :func:`flexarm_env.dynamics.swap_payload`).
    """
    rates = _link_rates(model, x)
    momentum = np.einsum("ij...,j...->i...", model.mass_matrix(old_mass), rates)
    gained = np.einsum("ij...,j...->i...", _inverse(model.mass_matrix(new_mass)), momentum)
    return _set_link_rates(model, x, np.where(np.asarray(new_mass) > np.asarray(old_mass), gained, rates))


def hammer_hit(model: BeamModel, x: Array, tip_mass: Any, impulse: Any) -> Array:
    """A tangential impulse ``I`` (N·s) at the tip: ``M Δẏ = I l e_t``. Returns a new state."""
    rates = _link_rates(model, x)
    kick = np.zeros_like(rates)
    kick[1] = np.asarray(impulse, float) * model.link.length
    inverse = _inverse(model.mass_matrix(tip_mass))
    return _set_link_rates(model, x, rates + np.einsum("ij...,j...->i...", inverse, kick))


def _inverse(mass: Array) -> Array:
    if mass.ndim == 2:
        return np.asarray(np.linalg.inv(mass), dtype=np.float64)
    return np.moveaxis(np.asarray(np.linalg.inv(np.moveaxis(mass, -1, 0)), dtype=np.float64), 0, -1)


def _static_residual(
    model: BeamModel, theta_m0: float, tip_mass: float, z: list[float], jacobian: bool = True
) -> tuple[list[float], list[list[float]] | None]:
    """The static residual ``Q(z)`` (N·m) that :func:`equilibrium` solves, and its Jacobian ``∂Q/∂z`` (N·m/rad).

    For one arm on plain floats. ``z`` is ``[θb, θt, r2 …]`` with backlash (rad), ``[θt, r2 …]``
    without (then ``θb = θm``, fixed, and the hub's row is dropped). See :func:`_link_statics`.
    """
    if model.backlash:
        return _link_statics(model, theta_m0, tip_mass, z, jacobian)
    forces, jac = _link_statics(model, theta_m0, tip_mass, [theta_m0, *z], jacobian)
    return forces[1:], None if jac is None else [row[1:] for row in jac[1:]]


def _link_statics(
    model: BeamModel, theta_m0: float, tip_mass: float, y: list[float], jacobian: bool = True
) -> tuple[list[float], list[list[float]] | None]:
    """The forces ``Q`` (N·m) on all the link coordinates ``y = [θb, θt, r2 …]`` (rad) at rest, and ``∂Q/∂y``.

    The rates are 0, so the damping drops out:
    ``Q = −K y − M g l cos θt e_t − Mb g l G cos θb + e_b Mb g l sin θb w̄(y)`` (the terms of
    :func:`_link_forces`, in its order, on plain floats), plus with backlash on the hub's row the
    gear torque ``kg (δ − s b)`` (:func:`gear_torque` at rest, ``δ = θm − θb``, ``s = sign δ``)
    while the teeth are in contact, which adds ``−kg`` to ``∂Q_b/∂θb``.
    """
    link, motor = model.link, model.motor
    dofs = model.dofs
    stiffness = model.stiffness_matrix.tolist()
    gravity, mean = model.gravity_vector.tolist(), model.mean_vector.tolist()
    mgl = tip_mass * link.gravity * link.length
    mbgl = link.beam_mass * link.gravity * link.length
    forces = []
    for r in range(dofs):  # −K y, each row over K's nonzero entries in order (_stiffness_product)
        row: float | None = None
        for c in range(dofs):
            k = stiffness[r][c]
            if k != 0.0:
                row = k * y[c] if row is None else row + k * y[c]
        forces.append(0.0 if row is None else -row)
    sin_t, cos_t = math.sin(y[1]), math.cos(y[1])
    forces[1] -= mgl * cos_t
    sin_b, cos_b = math.sin(y[0]), math.cos(y[0])
    w_bar = mean[0] * y[0]
    for k in range(1, dofs):
        w_bar = w_bar + mean[k] * y[k]
    if mbgl:
        for r in range(dofs):
            forces[r] -= mbgl * gravity[r] * cos_b
        forces[0] += mbgl * sin_b * w_bar
    contact = False
    if model.backlash:
        delta = theta_m0 - y[0]
        penetration = abs(delta) - 0.5 * motor.backlash
        contact = penetration > 0
        if contact:
            forces[0] += math.copysign(motor.gear_stiffness * penetration, delta)
    if not jacobian:
        return forces, None
    jac = [[-k for k in row] for row in stiffness]
    jac[1][1] += mgl * sin_t
    if mbgl:
        for r in range(dofs):
            jac[r][0] += mbgl * gravity[r] * sin_b
        for c in range(dofs):
            jac[0][c] += mbgl * sin_b * mean[c]
        jac[0][0] += mbgl * cos_b * w_bar
    if contact:
        jac[0][0] -= motor.gear_stiffness
    return forces, jac


#: Newton iterations of :func:`equilibrium` before it hands the solve to scipy's ``hybr``.
_NEWTON_ITERATIONS = 30


def _newton_equilibrium(model: BeamModel, theta_m0: float, tip_mass: float, z0: list[float]) -> list[float] | None:
    """The free coordinates of the static equilibrium by Newton's method from ``z0``; None if it does not converge.

    Stops when a step is within 1e-15 of the coordinates' scale (``max(1, |z|)`` rad), or when a step no
    longer shrinks the largest residual and was already below 1e-12 of that scale (the residual at its
    rounding floor, where the quadratic convergence leaves the point within rounding; the better point
    kept). A step that does not shrink the residual while larger, a singular Jacobian or 30 steps: None.
    """
    z = list(z0)
    forces, jac = _static_residual(model, theta_m0, tip_mass, z)
    norm = max(abs(f) for f in forces)
    for _ in range(_NEWTON_ITERATIONS):
        assert jac is not None
        try:
            step = np.linalg.solve(np.array(jac), np.array(forces)).tolist()
        except np.linalg.LinAlgError:  # a singular Jacobian
            return None
        if not all(math.isfinite(d) for d in step):
            return None
        trial = [v - d for v, d in zip(z, step)]
        size = max(abs(d) for d in step)
        scale = max(1.0, max(abs(v) for v in trial))
        trial_forces, trial_jac = _static_residual(model, theta_m0, tip_mass, trial)
        trial_norm = max(abs(f) for f in trial_forces)
        if not trial_norm < norm:  # no progress (or a nan): converged only at the rounding floor
            return z if size <= 1e-12 * scale else None
        z, forces, jac, norm = trial, trial_forces, trial_jac, trial_norm
        if size <= 1e-15 * scale:
            return z
    return None


def equilibrium(model: BeamModel, theta_m0: float, tip_mass: float) -> tuple[tuple[float, ...], float]:
    """Rest in static equilibrium with the motor held at ``theta_m0`` (rad) by a torque.

    Solves ``Q(y) = 0`` (N·m) for the free link coordinates (the teeth in contact on the side that
    gravity loads, with backlash) by Newton's method with the analytic Jacobian
    (:func:`_static_residual`), from the rigid gear's and link's deflection under the static load,
    to machine precision. Where Newton does not converge, and with backlash within ``b`` (half the
    backlash) of a vertical arm, where the hub can also rest in the dead zone, with scipy's
    ``root`` (``hybr``, a finite-difference Jacobian) from the same guess, as before.

    Parameters
    ----------
    model : BeamModel
    theta_m0 : float
        Motor angle (rad).
    tip_mass : float
        Tip payload ``M`` (kg).

    Returns
    -------
    state, torque
        The state components (floats; rad, rad/s) and the motor torque that holds it (N·m).

    Raises
    ------
    ValueError
        If no equilibrium is found.
    """
    link, motor = model.link, model.motor
    gl = link.gravity * link.length
    load = (tip_mass + 0.5 * link.beam_mass) * gl * math.cos(theta_m0)
    side = 1.0 if load >= 0 else -1.0
    theta_b0 = (
        theta_m0 - side * (0.5 * motor.backlash + abs(load) / motor.gear_stiffness) if model.backlash else theta_m0
    )
    guess = [theta_b0 - load / link.stiffness] + [0.0] * (model.n_modes - 1)
    z0 = ([theta_b0] if model.backlash else []) + guess
    # Within b of a vertical arm the hub can also rest in the dead zone (the arm upright, no gear torque),
    # an equilibrium besides the one on the teeth: there hybr's choice between them is kept.
    upright = math.remainder(theta_m0 - 0.5 * math.pi, math.pi)
    z = None
    if not (model.backlash and abs(upright) <= 0.5 * motor.backlash):
        z = _newton_equilibrium(model, theta_m0, tip_mass, z0)
    if z is None:
        z = _hybr_equilibrium(model, theta_m0, tip_mass, z0)
    out = [0.0] * model.n_state
    out[0] = theta_m0
    free = z
    if model.backlash:
        out[4], free = z[0], z[1:]
    out[2] = free[0]
    for k in range(model.n_modes - 1):
        out[model.mode_index + 2 * k] = free[k + 1]
    if model.backlash:  # gear_torque at rest, on floats
        delta = theta_m0 - out[4]
        penetration = abs(delta) - 0.5 * motor.backlash
        if penetration > 0:
            torque = math.copysign(motor.gear_stiffness * penetration, delta)
        else:  # in the dead zone (its sign of zero)
            torque = float(gear_torque(delta, 0.0, motor))
    else:  # the hub's row of Q, the motor's torque
        torque = -_link_statics(model, theta_m0, tip_mass, [theta_m0, *free], jacobian=False)[0][0]
    return tuple(float(v) for v in out), torque


def _hybr_equilibrium(model: BeamModel, theta_m0: float, tip_mass: float, z0: list[float]) -> list[float]:
    """:func:`equilibrium`'s free coordinates by scipy's ``hybr`` (finite-difference Jacobian) from ``z0``."""
    from scipy.optimize import root

    def residual(z: Array) -> Array:
        return np.array(_static_residual(model, theta_m0, tip_mass, z.tolist(), jacobian=False)[0])

    scale = model.link.stiffness
    sol = root(lambda z: residual(z) / scale, np.array(z0), method="hybr", tol=1e-15)
    worst = float(np.max(np.abs(residual(sol.x))))
    if not sol.success and worst > 1e-9 * scale:
        raise ValueError(f"no static equilibrium found at theta_m0={theta_m0!r} rad, tip mass {tip_mass!r} kg")
    return [float(v) for v in sol.x]
