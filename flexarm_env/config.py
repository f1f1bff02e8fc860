"""One validated configuration for FlexArm-v1 and its vector env: :class:`EnvConfig`.

Both envs take the same arguments; they are checked once here, with errors that name the bad
value, and held in one frozen object. A tier (``paper``, ``rig``, ``hard``) is a named
:class:`EnvConfig` of :mod:`flexarm_env.presets`; :meth:`EnvConfig.with_values` changes any
parameter by its dotted path (``"sensors.torque_noise_std"``), as sweeps do.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from flexarm_env.params import (
    TABLE1_PAYLOADS,
    FaultParams,
    LinkParams,
    MotorParams,
    RewardParams,
    SensorParams,
    check_mass,
)
from flexarm_env.plant import fastest_frequency
from flexarm_env.scenarios import SCENARIOS, Scenario

#: What counts as a whole number and as a real number in an argument (``bool`` is excluded where
#: checked): Python's and numpy's, as the ``numbers`` ABCs register them, in a form type checkers follow.
INTEGER_TYPES = (int, np.integer)
REAL_TYPES = (int, float, np.integer, np.floating)
MOTOR_MODELS = ("servo", "ideal")
CONTROL_MODES = ("motor_position", "torque")
RENDER_MODES = ("rgb_array",)
#: The most RK4 steps one ``step()`` may take (``frame_skip × substeps``): the bound on the work per step.
MAX_INTEGRATION_STEPS = 10_000
#: The parameter dataclasses of a config, by the name a dotted path starts with.
PARAMETER_GROUPS = {
    "link": "link",
    "motor": "motor_params",
    "motor_params": "motor_params",
    "sensors": "sensors",
    "faults": "faults",
    "reward": "reward_weights",
    "reward_weights": "reward_weights",
}


def _whole(value: Any, name: str, low: int = 1) -> int:
    if (
        isinstance(value, bool)
        or not isinstance(value, INTEGER_TYPES)
        and not (isinstance(value, float) and value.is_integer())
    ):
        raise ValueError(f"{name} must be a whole number >= {low}, got {value!r}")
    if int(value) < low:
        raise ValueError(f"{name} must be a whole number >= {low}, got {value!r}")
    return int(value)


def _positive(value: Any, name: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, REAL_TYPES) or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0 {unit}, got {value!r}")
    return float(value)


def check_payload(payload: Any, name: str = "payload", link: LinkParams | None = None) -> float | str | None:
    """``payload`` if it is None, a Table 1 name or a mass in kg; ValueError naming it otherwise.

    With ``link``, a mass must also be one the beam can hold at rest (``m g l < c``) and, on a beam
    with mass, exceed ``Mb/2`` (the payload is the static-equivalent tip mass ``M + Mb/2``).
    """
    if payload is None:
        return None
    if isinstance(payload, str):
        if payload not in TABLE1_PAYLOADS:
            raise ValueError(f"{name} name must be one of {sorted(TABLE1_PAYLOADS)}, got {payload!r}")
        return payload
    if isinstance(payload, bool) or not isinstance(payload, REAL_TYPES):
        raise ValueError(f"{name} must be a mass in kg or a Table 1 name, got {payload!r}")
    mass = check_mass(payload, name)
    if link is not None:
        if mass * link.gravity * link.length >= link.stiffness:
            raise ValueError(
                f"{name} {payload!r} kg is too heavy for the beam to hold at rest "
                f"(m g l >= c = {link.stiffness} N·m/rad)"
            )
        if mass <= 0.5 * link.beam_mass:
            raise ValueError(
                f"{name} {payload!r} kg leaves no tip mass on a beam of {link.beam_mass} kg (it must exceed Mb/2)"
            )
    return mass


@dataclass(frozen=True)
class EnvConfig:
    """Everything FlexArm-v1 (single or vector) is built from.

    Parameters
    ----------
    scenario : str or Scenario
        ``exp1``, ``exp2``, ``exp3``, ``pick_and_place``, ``mix`` or a :class:`Scenario`.
    payload : float or str, optional
        Initial payload (kg) or a Table 1 name (``m1``, ``m2``, ``m3``); None: the scenario's.
    motor : str
        ``"servo"`` (the drive's position loop) or ``"ideal"`` (``θm`` follows the command exactly).
    control_mode : str
        ``"motor_position"`` (the action offsets the drive's command) or ``"torque"``.
    noise : bool
        Sensor noise, bias, drift, pickup and quantization on (True) or off.
    frame_skip : int
        Sensor samples per env step (>= 1).
    link, motor_params, sensors, faults, reward_weights
        The parameter dataclasses of :mod:`flexarm_env.params`.
    offset_limit : float
        Drive command offset at ``|a| = 1`` (rad), ``control_mode="motor_position"``: the action asks
        the drive for ``θcmd = θref + a · offset_limit``.
    offset_rate : float
        Fastest change of that offset (rad/s), the drive's rate limit on the correction: the
        offset moves towards ``a · offset_limit`` by at most ``offset_rate · dt`` per sample;
        ``inf`` for none. The default 2 rad/s lets a full-scale correction follow the first mode
        of the lightest payload (``ω1 · offset_limit ≈ 67 rad/s · 0.025 rad ≈ 1.7 rad/s`` at
        0.5 kg); 0.2 rad/s keeps a uniformly random policy alive for about a second at 100 Hz but
        makes every controller, the oracle included, lose the beam on large payload swaps
        (docs/environment.md). ``offset_limit=0.1, offset_rate=inf`` gives large unlimited corrections (about 250 N·m of
        gauge torque at full scale, far past the strain limit).
    strain_limit : float
        The episode terminates when the true base torque exceeds it (N·m).
    substeps : int, optional
        RK4 steps per sensor sample; None takes :attr:`min_substeps` (1 for the massless beam).
    scenario_kwargs : mapping
        Keyword arguments of the scenario's builder (for a scenario given by name).
    scenario_defaults : mapping of str to mapping
        The tier's default keyword arguments per scenario name, under ``scenario_kwargs``.
    render_mode : str, optional
        None or ``"rgb_array"``.
    preset : str
        The tier this configuration started from (for the record).
    """

    scenario: str | Scenario = "exp1"
    payload: float | str | None = None
    motor: str = "servo"
    control_mode: str = "motor_position"
    noise: bool = True
    frame_skip: int = 1
    link: LinkParams = field(default_factory=LinkParams)
    motor_params: MotorParams = field(default_factory=MotorParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    faults: FaultParams = field(default_factory=FaultParams)
    reward_weights: RewardParams = field(default_factory=RewardParams)
    offset_limit: float = 0.025
    offset_rate: float = 2.0
    strain_limit: float = 45.0
    substeps: int | None = None
    scenario_kwargs: Mapping[str, Any] = field(default_factory=dict)
    scenario_defaults: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    render_mode: str | None = None
    preset: str = "paper"

    def __post_init__(self) -> None:
        if not isinstance(self.scenario, Scenario):
            if not isinstance(self.scenario, str) or self.scenario not in SCENARIOS:
                raise ValueError(f"unknown scenario {self.scenario!r}; choose one of {sorted(SCENARIOS)}")
        check_payload(self.payload, link=self.link if isinstance(self.link, LinkParams) else None)
        if self.motor not in MOTOR_MODELS:
            raise ValueError(f"motor must be one of {MOTOR_MODELS}, got {self.motor!r}")
        if self.control_mode not in CONTROL_MODES:
            raise ValueError(f"control_mode must be one of {CONTROL_MODES}, got {self.control_mode!r}")
        if self.motor == "ideal" and self.control_mode == "torque":
            raise ValueError("control_mode='torque' needs motor='servo': the ideal motor has no dynamics")
        if not isinstance(self.noise, (bool, np.bool_)):
            raise ValueError(f"noise must be True or False, got {self.noise!r}")
        object.__setattr__(self, "noise", bool(self.noise))
        object.__setattr__(self, "frame_skip", _whole(self.frame_skip, "frame_skip"))
        if self.substeps is not None:
            object.__setattr__(self, "substeps", _whole(self.substeps, "substeps"))
        for name, cls in (
            ("link", LinkParams),
            ("motor_params", MotorParams),
            ("sensors", SensorParams),
            ("faults", FaultParams),
            ("reward_weights", RewardParams),
        ):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}, got {getattr(self, name)!r}")
        object.__setattr__(self, "offset_limit", _positive(self.offset_limit, "offset_limit", "rad"))
        if isinstance(self.payload, REAL_TYPES) and not isinstance(self.payload, bool):
            # the tip mode's frequency sqrt(c / (m l²)) must stay within reach of the RK4 step (ω h < 2.8)
            omega = math.sqrt(self.link.stiffness / (float(self.payload) * self.link.length**2))
            if omega * self.sensors.dt / self.rk4_substeps > 2.5:
                raise ValueError(
                    f"payload {self.payload!r} kg is too light for the integrator: its tip mode at {omega:.3g} rad/s "
                    f"needs more than {self.rk4_substeps} RK4 substeps per {self.sensors.dt} s sample"
                )
        object.__setattr__(self, "strain_limit", _positive(self.strain_limit, "strain_limit", "N·m"))
        rate = self.offset_rate
        if isinstance(rate, bool) or not isinstance(rate, REAL_TYPES) or not rate > 0 or math.isnan(rate):
            raise ValueError(f"offset_rate must be a number > 0 rad/s (inf for no limit), got {rate!r}")
        object.__setattr__(self, "offset_rate", float(rate))
        if self.render_mode is not None and self.render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {self.render_mode!r}")
        for name in ("scenario_kwargs", "scenario_defaults"):
            value = getattr(self, name)
            if not isinstance(value, Mapping):
                raise ValueError(f"{name} must be a mapping, got {value!r}")
        object.__setattr__(self, "scenario_kwargs", dict(self.scenario_kwargs))
        object.__setattr__(self, "scenario_defaults", {str(k): dict(v) for k, v in self.scenario_defaults.items()})
        work = self.frame_skip * self.rk4_substeps
        if work > MAX_INTEGRATION_STEPS:
            raise ValueError(
                f"frame_skip × substeps = {self.frame_skip} × {self.rk4_substeps} = {work} RK4 steps per env step; "
                f"at most {MAX_INTEGRATION_STEPS} are allowed"
            )
        if self.motor_params.backlash > 0 and self.motor_params.hub_inertia <= 0 and self.link.beam_mass <= 0:
            raise ValueError(
                "motor_params.backlash > 0 needs hub_inertia > 0 or link.beam_mass > 0 (the hub's inertia)"
            )
        if not isinstance(self.preset, str):
            raise ValueError(f"preset must be a name, got {self.preset!r}")

    # ------------------------------------------------------------------ derived
    @property
    def effective_sensors(self) -> SensorParams:
        """The sensors as the env runs them: :meth:`SensorParams.noiseless` when ``noise`` is False."""
        return self.sensors if self.noise else self.sensors.noiseless()

    @property
    def lumped(self) -> bool:
        """True for the paper's plant: massless beam (eq. 1) on a rigid gear."""
        return self.link.lumped and self.motor_params.backlash == 0

    @property
    def paper_sensors(self) -> bool:
        """True when the strain-gauge channel is the paper tier's (white noise, bias, ADC) without faults."""
        return self.sensors.ideal_channel and not self.faults.active

    @property
    def min_substeps(self) -> int:
        """The fewest RK4 steps per sample that keep ``ω h <= 1`` for the plant's fastest mode."""
        if self.lumped:
            return 1
        omega = fastest_frequency(self.link, self.motor_params)
        return max(1, math.ceil(omega * self.sensors.dt))

    @property
    def rk4_substeps(self) -> int:
        """The substeps the env runs: ``substeps``, or :attr:`min_substeps` when it is None."""
        return self.min_substeps if self.substeps is None else int(self.substeps)

    @property
    def dt(self) -> float:
        """Control period (s): the sensor period times ``frame_skip``."""
        return self.sensors.dt * self.frame_skip

    def scenario_arguments(self, spec: str | Scenario) -> dict[str, Any]:
        """Keyword arguments for building ``spec``: the tier's defaults under the config's own.

        The config's ``scenario_kwargs`` apply to its own scenario only; another scenario given at
        reset gets the tier's defaults alone.
        """
        if isinstance(spec, Scenario):
            return {}
        own = self.scenario_kwargs if spec == self.scenario else {}
        return {**self.scenario_defaults.get(spec, {}), **own}

    # ------------------------------------------------------------------ changes
    def replace(self, **changes: Any) -> EnvConfig:
        """A new config with some fields replaced (validated again)."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(f"unknown env arguments {unknown}; the arguments are {sorted(names)}")
        return replace(self, **changes)

    def with_values(self, values: Mapping[str, Any]) -> EnvConfig:
        """A new config with parameters changed by dotted path, e.g. ``{"sensors.torque_noise_std": 0.4}``.

        A path is ``group.field`` with ``group`` one of ``link``, ``motor``, ``sensors``, ``faults``,
        ``reward``, or a top-level field name (``strain_limit``). ValueError names a bad path or value.
        """
        groups: dict[str, dict[str, Any]] = {}
        top: dict[str, Any] = {}
        for path, value in values.items():
            head, dot, name = str(path).partition(".")
            if not dot:
                top[head] = value
                continue
            if head not in PARAMETER_GROUPS:
                raise ValueError(
                    f"unknown parameter group {head!r} in {path!r}; choose one of {sorted(PARAMETER_GROUPS)}"
                )
            attr = PARAMETER_GROUPS[head]
            known = {f.name for f in fields(getattr(self, attr))}
            if name not in known:
                raise ValueError(f"unknown parameter {path!r}; {head} has {sorted(known)}")
            groups.setdefault(attr, {})[name] = value
        changes = {attr: replace(getattr(self, attr), **fields_) for attr, fields_ in groups.items()}
        return self.replace(**changes, **top)

    def value(self, path: str) -> Any:
        """The parameter at a dotted path (see :meth:`with_values`)."""
        head, dot, name = path.partition(".")
        if not dot:
            return getattr(self, head)
        if head not in PARAMETER_GROUPS:
            raise ValueError(f"unknown parameter group {head!r} in {path!r}")
        return getattr(getattr(self, PARAMETER_GROUPS[head]), name)


__all__ = ["CONTROL_MODES", "MAX_INTEGRATION_STEPS", "MOTOR_MODELS", "EnvConfig", "check_payload"]
