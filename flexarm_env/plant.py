"""The plant as the envs step it: one interface over the paper's link and the rig's beam and gear.

:class:`LumpedPlant` is the paper's model (eq. 1 on a rigid gear) through the kernels of
:mod:`flexarm_env.dynamics`; :class:`BeamPlant` is the beam with mass and the gear with backlash
of :mod:`flexarm_env.beam`. Both hold no episode state: the vector env passes them its arrays
(state components, one array of shape ``(N,)`` each, and the per-arm data returned by
``payload_data``). Payloads are in kg of the paper's tip mass: on the beam, the static-equivalent
tip mass ``M + Mb/2`` (see :class:`BeamPlant`).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flexarm_env import beam, dynamics
from flexarm_env.episode import apply_events, initial_conditions
from flexarm_env.params import LinkParams, MotorParams

Components = tuple[Any, ...]


class LumpedPlant:
    """The paper's link, eq. (1), on a rigid gear: state ``[θm, θm', θt, θt']``.

    Parameters
    ----------
    link, motor : LinkParams, MotorParams
        ``link.beam_mass`` must be 0 and ``motor.backlash`` 0.
    """

    n_state = 4
    base_index = 0

    def __init__(self, link: LinkParams, motor: MotorParams) -> None:
        if not link.lumped or motor.backlash > 0:
            raise ValueError("LumpedPlant needs a massless beam and a rigid gear; use BeamPlant")
        self.link, self.motor = link, motor

    def payload_data(self, payload: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per-arm data the step needs: the payload itself (kg)."""
        return payload

    def update_data(self, data: Any, index: Any, payload: Any) -> Any:
        """``data`` with the arms ``index`` at new payloads (kg); in place where it can be."""
        data[index] = payload
        return data

    def put_data(self, data: Any, index: Any, column: Any) -> None:
        """Write ``column`` into ``data`` at the arms ``index``, in place.

        ``column`` is :meth:`payload_data` of the arms ``index``, or of one arm for all of them.
        """
        data[index] = column

    def step(
        self,
        x: Components,
        data: Any,
        dt: float,
        substeps: int,
        torque: Any = None,
        stages: Any = None,
        start: Any = None,
        offset: Any = 0.0,
    ) -> Components:
        """Advance by one sample: motor torque ``torque`` held, or the motor on the stage table ``stages``."""
        if stages is None:
            return dynamics.step_torque_components(x, data, torque, dt, self.link, self.motor, substeps, np)
        return dynamics.step_prescribed_stages(
            x, data, stages[0], stages[1], start, offset, dt, self.link, substeps, np
        )

    def gauge(self, x: Components, data: Any, torque: Any = None, path: Any = None) -> Any:
        """True strain-gauge torque ``Γ = c (θm − θt)`` (N·m), eq. (3)."""
        return dynamics.coupling_torque(x[0], x[2], self.link)

    def equilibrium(self, theta_m0: float, payload: float) -> tuple[Components, float, float]:
        """Rest with the motor at ``theta_m0`` (rad): state floats, drive integral (rad·s), motor torque (N·m)."""
        return initial_conditions(theta_m0, payload, self.link, self.motor)

    def events(
        self, x: Components, payload: float, gripper: float, hits: Any, events: Any
    ) -> tuple[Components, float, float, str | None]:
        """One arm's hammer hits and payload swaps of one sample (floats); see :func:`episode.apply_events`."""
        rate, payload, gripper, kind = apply_events(x[3], payload, gripper, hits, events, self.link)
        return (x[0], x[1], x[2], rate), payload, gripper, kind

    def energy(self, x: Components, payload: Any) -> Any:
        """Mechanical energy (J)."""
        return dynamics.total_energy(np.stack(np.broadcast_arrays(*x), axis=-1), payload, self.link, self.motor)


class BeamPlant:
    """The rig's link: the beam with mass (``link.beam_mass``) and the gear with backlash.

    The payload the envs and scenarios speak of is the *static-equivalent tip mass*
    ``m = M + Mb/2``: the mass at the tip of the paper's massless beam that loads the strain gauge
    as the payload ``M`` and the beam of mass ``Mb`` do at rest (the beam's weight acts at its
    middle). It is what a massless-beam estimator identifies from the gauge, what the paper's
    Table 1 masses must be for its estimator to have reached 2 % of them on a real beam, and what
    ``info["payload"]`` reports; a swap of ``Δm`` changes the tip mass ``M`` by ``Δm``.

    Parameters
    ----------
    link, motor : LinkParams, MotorParams
    prescribed : bool
        The motor is prescribed (the ideal motor): the data hold the inverse of the free block.
    """

    def __init__(self, link: LinkParams, motor: MotorParams, prescribed: bool = False) -> None:
        self.link, self.motor = link, motor
        self.model = beam.BeamModel(link, motor)
        self.n_state = self.model.n_state
        self.base_index = self.model.base_index
        self.prescribed = prescribed
        self._base_prescribed = prescribed and not self.model.backlash

    def tip_mass(self, payload: Any) -> Any:
        """The physical tip mass ``M = m − Mb/2`` (kg) of a payload ``m``; ValueError if not > 0."""
        m = np.asarray(payload, dtype=float) - 0.5 * self.link.beam_mass
        if np.any(m <= 0):
            raise ValueError(
                f"payload {payload!r} kg leaves no tip mass on a beam of {self.link.beam_mass!r} kg: "
                f"the payload is the static-equivalent tip mass M + Mb/2 and must exceed {0.5 * self.link.beam_mass} kg"
            )
        return m if m.ndim else float(m)

    def payload_data(self, payload: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per-arm data the step needs: the tip masses (kg) and the inverse mass matrices (D, D, N)."""
        tip = np.array(self.tip_mass(payload), dtype=float).reshape(-1)
        return tip, self.model.inverse_mass(tip, self._base_prescribed)

    def update_data(self, data: Any, index: Any, payload: Any) -> Any:
        """``data`` with the arms ``index`` at new payloads (kg)."""
        tip, inverse = data
        tip = tip.copy()
        tip[index] = self.tip_mass(payload)
        inverse = inverse.copy()
        inverse[..., index] = self.model.inverse_mass(np.atleast_1d(tip[index]), self._base_prescribed)
        return tip, inverse

    def put_data(self, data: Any, index: Any, column: Any) -> None:
        """Write ``column`` into ``data`` at the arms ``index``, in place.

        ``column`` is :meth:`payload_data` of the arms ``index``, or of one arm for all of them.
        """
        tip, inverse = data
        tip[index] = column[0]
        inverse[..., index] = column[1]

    def step(
        self,
        x: Components,
        data: Any,
        dt: float,
        substeps: int,
        torque: Any = None,
        stages: Any = None,
        start: Any = None,
        offset: Any = 0.0,
    ) -> Components:
        """Advance by one sample (see :func:`flexarm_env.beam.rk4_step`); ``stages`` is the stage table (3, L)."""
        tip, inverse = data
        xs = np.array(np.broadcast_arrays(*x), dtype=float)
        path = None
        if stages is not None:
            index = np.asarray(start)[None] + np.arange(3 * substeps + 1)[:, None]  # (entries, N)
            path = (stages[0][index], stages[1][index], stages[2][index])
        out = beam.rk4_step(self.model, xs, tip, inverse, dt, substeps, torque=torque, stages=path, offset=offset)
        return tuple(out)

    def gauge(self, x: Components, data: Any, torque: Any = None, path: Any = None) -> Any:
        """True strain-gauge torque (N·m), :func:`flexarm_env.beam.gauge_torque`, with the drive's held input."""
        tip, inverse = data
        xs = np.array(np.broadcast_arrays(*x), dtype=float)
        dx = beam.derivatives(self.model, xs, tip, inverse, torque, path)
        return beam.gauge_torque(self.model, xs, dx, tip)

    def rest_gauge(self, x: Components, data: Any) -> Any:
        """:meth:`gauge` (N·m) at a static equilibrium held by the motor's torque (:meth:`equilibrium`).

        At rest the rates and accelerations are 0 (to the equilibrium's rounding), so this is
        :func:`flexarm_env.beam.gauge_torque` with a zero derivative, without
        :func:`~flexarm_env.beam.derivatives`. ``x``: the state components, floats of one arm (the
        cheaper) or arrays of shape (N,); ``data``: :meth:`payload_data` of the arms; shape (N,).
        """
        xs = np.array(np.broadcast_arrays(*x), dtype=float)
        return beam.gauge_torque(self.model, xs, np.zeros_like(xs), data[0])

    def equilibrium(self, theta_m0: float, payload: float) -> tuple[Components, float, float]:
        """Rest with the motor at ``theta_m0`` (rad): state floats, drive integral (rad·s), motor torque (N·m)."""
        return _beam_equilibrium(self.link, self.motor, float(theta_m0), float(payload))

    def events(
        self, x: Components, payload: float, gripper: float, hits: Any, events: Any
    ) -> tuple[Components, float, float, str | None]:
        """One arm's hammer hits, then its payload swaps, of one sample (floats).

        Hits: ``M Δẏ = I l e_t``; swaps conserve the link's generalized momentum; leaks (payload
        ramps) and blind swaps as :func:`flexarm_env.episode.apply_events`.
        """
        xs = np.array(x, dtype=float)
        kind = None
        for hit in hits:
            xs = beam.hammer_hit(self.model, xs, self.tip_mass(payload), hit.impulse)
        for event in events:
            if event.kind != "leak":
                xs = beam.swap_payload(self.model, xs, self.tip_mass(payload), self.tip_mass(event.mass))
                payload = event.mass
            if not event.blind and event.kind in ("grasp", "release"):
                gripper = 1.0 if event.kind == "grasp" else 0.0
            kind = event.kind
        return tuple(float(v) for v in xs), payload, gripper, kind

    def energy(self, x: Components, payload: Any) -> Any:
        """Mechanical energy (J), :func:`flexarm_env.beam.total_energy`."""
        return beam.total_energy(self.model, np.array(np.broadcast_arrays(*x), dtype=float), self.tip_mass(payload))


@lru_cache(maxsize=1024)
def _beam_equilibrium(
    link: LinkParams, motor: MotorParams, theta_m0: float, payload: float
) -> tuple[Components, float, float]:
    plant = BeamPlant(link, motor)
    state, torque = beam.equilibrium(plant.model, theta_m0, plant.tip_mass(payload))
    integral = torque / motor.ki if motor.ki > 0 else 0.0
    return state, integral, torque


def make_plant(link: LinkParams, motor: MotorParams, prescribed: bool = False) -> LumpedPlant | BeamPlant:
    """The plant of a link and a motor: :class:`LumpedPlant` for the paper's model, else :class:`BeamPlant`."""
    if link.lumped and motor.backlash == 0:
        return LumpedPlant(link, motor)
    return BeamPlant(link, motor, prescribed)


@lru_cache(maxsize=64)
def fastest_frequency(link: LinkParams, motor: MotorParams) -> float:
    """Highest natural frequency (rad/s) of the linearized beam and gear, over the payloads that matter.

    The beam's highest assumed mode with the lightest tip (10 % of the beam's mass), and the gear
    contact's ``sqrt((kg + c) / J_b)`` against the hub; sets the env's default RK4 substeps.
    """
    model = beam.BeamModel(link, motor)
    omega = 0.0
    if model.n_modes > 1:
        tip = 0.1 * link.beam_mass
        mass = model.mass_matrix(tip)[1:, 1:]
        stiffness = np.zeros_like(mass)
        stiffness[0, 0] = link.stiffness
        stiffness[1:, 1:] = np.diag(model.mode_stiffness)
        omega = float(np.sqrt(np.max(np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real)))
    if model.backlash:
        omega = max(omega, float(np.sqrt((motor.gear_stiffness + link.stiffness) / model.base_mass[0, 0])))
    return omega


__all__ = ["BeamPlant", "LumpedPlant", "fastest_frequency", "make_plant"]
