"""The difficulty tiers, as named :class:`~flexarm_env.config.EnvConfig` presets.

- ``paper``: the paper's model exactly, eq. (1): massless beam, rigid gear, white strain-gauge
  noise with a tare bias and a 16-bit ADC. Every test against theory runs on it.
- ``rig``: what the paper's model leaves out, in SI units (:data:`RIG`): the beam's own mass and
  higher modes (:mod:`flexarm_env.beam`), gear backlash behind the drive, and a strain-gauge channel
  with tare drift, mains pickup, an amplifier bandwidth and a delay behind the encoder. Its free
  values are fitted to the paper's Table 2 by ``flexarm calibrate`` (the estimators stay at their
  defaults; only the plant is fitted); the others are physical figures, justified in the docs.
- ``hard``: ``rig`` plus sensor faults (dropouts, stuck readings, bias jumps) and harder
  pick-and-place episodes: swaps during motion as well as at rest, blind swaps that the gripper
  flag does not show (an object's grasp and release alike), leaking payloads, and payloads
  across 0.5–5 kg (poses 80°/55°, so that the heaviest payload stays below the 45 N·m strain
  limit open loop).

``gym.make("FlexArm-v1", preset="rig")``, ``gym.make_vec(..., preset="rig")``,
``record(..., preset="rig")`` and ``--preset`` on the benchmark commands select a tier.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from flexarm_env.config import EnvConfig
from flexarm_env.params import FaultParams, LinkParams, MotorParams, SensorParams

#: The rig tier's values beyond the paper's Table 1. The fitted ones are marked: ``flexarm
#: calibrate --seeds 10`` (least squares on Table 2's 27 log times), rounded to two digits. Table 2
#: does not identify the drift or the backlash (halving or doubling either changes no cell); see
#: docs/rig.md for the fit, its sensitivity and each value's justification.
RIG: dict[str, Any] = {
    "link": LinkParams(beam_mass=0.30, n_modes=3, mode_damping=0.01),  # beam_mass: fitted
    "motor_params": MotorParams(backlash=2.0e-4, gear_stiffness=2.0e4, gear_damping=5.0, hub_inertia=0.02),  # fitted
    "sensors": SensorParams(
        torque_noise_std=0.33,  # fitted
        torque_bias_std=0.05,
        torque_drift=1.3e-3,  # fitted
        mains_amplitude=0.05,
        mains_frequency=50.0,
        torque_bandwidth=200.0,
        torque_delay=0.0005,
    ),
}

#: The hard tier's additions to ``rig``.
HARD_FAULTS = FaultParams(
    dropout_rate=0.5, dropout_duration=0.01, stuck_rate=0.2, stuck_duration=0.05, bias_jump_rate=0.1, bias_jump_std=0.3
)
_HARD_PICK_AND_PLACE: dict[str, Any] = {
    "poses_deg": (80.0, 55.0),
    "motion_swaps": 0.5,
    "blind_swaps": 0.5,
    "leaks": 0.3,
}
HARD_EPISODES: dict[str, dict[str, Any]] = {
    "pick_and_place": {"payload_range": (0.5, 5.0), **_HARD_PICK_AND_PLACE},
    "mix": {"payload_range": (0.5, 5.0), "pick_and_place_kwargs": _HARD_PICK_AND_PLACE},
}


def _paper() -> EnvConfig:
    return EnvConfig(preset="paper")


def _rig() -> EnvConfig:
    return EnvConfig(preset="rig", **RIG)


def _hard() -> EnvConfig:
    return replace(_rig(), preset="hard", faults=HARD_FAULTS, scenario_defaults=HARD_EPISODES)


_BUILDERS = {"paper": _paper, "rig": _rig, "hard": _hard}


def names() -> tuple[str, ...]:
    """The tiers, easiest first."""
    return tuple(_BUILDERS)


def get(name: str) -> EnvConfig:
    """The :class:`EnvConfig` of tier ``name`` (``paper``, ``rig`` or ``hard``); ValueError names a bad one."""
    if not isinstance(name, str) or name not in _BUILDERS:
        raise ValueError(f"unknown preset {name!r}; choose one of {list(_BUILDERS)}")
    return _BUILDERS[name]()


def parse(preset: str | Sequence[str]) -> tuple[str, ...]:
    """The tiers that ``preset`` names: one name, a comma list (``"rig,hard"``) or a sequence of names.

    Raises
    ------
    ValueError
        Naming an unknown tier, or when ``preset`` names none or one twice.
    """
    items = [p.strip() for p in preset.split(",")] if isinstance(preset, str) else list(preset)
    bad = [p for p in items if not isinstance(p, str) or p not in _BUILDERS]
    if bad or not items:
        raise ValueError(f"unknown preset {bad or preset!r}; choose from {', '.join(_BUILDERS)}")
    twice = sorted({p for p in items if items.count(p) > 1})
    if twice:
        raise ValueError(f"preset names {', '.join(map(repr, twice))} twice: {preset!r}")
    return tuple(items)


def build_config(config: EnvConfig | None = None, preset: str | None = None, **arguments: Any) -> EnvConfig:
    """The config of an env built with ``config`` or ``preset`` and explicit arguments.

    Parameters
    ----------
    config : EnvConfig, optional
        A complete configuration; cannot be combined with ``preset``.
    preset : str, optional
        A tier of this module (default ``"paper"``).
    **arguments
        :class:`EnvConfig` fields; None means "not given" (the preset's value stays). A parameter
        dataclass given here replaces the preset's whole (use :meth:`EnvConfig.with_values` to
        change one field).
    """
    if config is not None and preset is not None:
        raise ValueError("give either config= or preset=, not both")
    if config is not None and not isinstance(config, EnvConfig):
        raise ValueError(f"config must be an EnvConfig, got {config!r}")
    base = config if config is not None else get("paper" if preset is None else preset)
    given = {k: v for k, v in arguments.items() if v is not None}
    return base.replace(**given) if given else base


__all__ = ["HARD_EPISODES", "HARD_FAULTS", "RIG", "build_config", "get", "names", "parse"]
