"""LQG on the tier's design model: the ``oracle_lqg`` controller (true payload, true model, the sensors).

The oracle that the others are scored under. It knows what no estimator does, the true payload
(``info["payload"]``, fed through :meth:`LQGController.observe_info`) and the tier's own model
(:func:`controllers.design_model.design_model` of the env's ``config``), and it sees only what every
controller sees: the encoder's angle and rate and the strain-gauge reading of the observation. It
does not know the faults.

Its design at a payload is :func:`controllers.lqg_design.lqg_design`: ``control.dlqr`` on the tip
and a stationary Kalman filter from ``control.dlqe`` on the encoder, its rate and the gauge, on the
design model (the equations are in :mod:`controllers.lqg_design`).

The model is of deviations about rest; the controller runs it about the reference. The feed-forward
of :class:`controllers.two_loop.TwoLoopController` (the tier's static sag and eq. (1)'s inertial
terms, at the true payload) moves the operating point with ``θref``; the measurements are taken
relative to what the tier's model gives for a tip resting on the reference (``Γ_ref = Γ0 cos θref``
plus eq. (1)'s inertial and damping terms, the encoder ``θref + Γ_ref / c_b`` with ``c_b`` the
model's base compliance at rest, its rate ``θref'``), and the filter's input is the offset beyond
the feed-forward, as applied after the action's clip.

Designs are made at the true payload rounded to :attr:`~controllers.lqg_design.LQGParams.payload_step`
and at the reference's pose rounded to :attr:`~controllers.lqg_design.LQGParams.pose_step` (about
0.1 s each, cached): a payload that changes during the episode, and a move, get their own design at
each step they cross. The filter's state carries over from one design to the next (one
configuration's models share their states).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.design_model import design_key
from controllers.lqg_design import Array, LQGDesign, LQGFilter, LQGParams, cached_design
from controllers.two_loop import OBS_SIZE, OBS_SIZES, TwoLoopController, TwoLoopParams
from flexarm_env.config import EnvConfig
from flexarm_env.params import check_mass


class LQGController:
    """LQG on the tier's model at the true payload, around the two-loop controller's feed-forward.

    A stable-baselines3 predictor; an oracle (it reads ``info["payload"]``, ``needs_info = True``).

    Parameters
    ----------
    dt : float
        Control period (s), the env's ``dt``; must equal ``config.dt``.
    config : EnvConfig
        The env's configuration (``env.config``): the model designed on.
    params : LQGParams, optional
    offset_limit : float, optional
        The env's ``offset_limit`` (rad); default the config's.
    name : str, optional
        Label (default ``"oracle_lqg"``).
    """

    needs_info = True

    def __init__(
        self,
        dt: float,
        *,
        config: EnvConfig | None = None,
        params: LQGParams | None = None,
        offset_limit: float | None = None,
        name: str | None = None,
    ) -> None:
        if not isinstance(config, EnvConfig):
            raise ValueError(f"oracle_lqg is designed on the env's model: config must be an EnvConfig, got {config!r}")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and abs(dt - config.dt) <= 1e-9 * config.dt):
            raise ValueError(f"dt must be the config's control period {config.dt!r} s, got {dt!r}")
        self.params = params or LQGParams()
        # The two-loop oracle supplies the feed-forward (the tier's sag, eq. (1)'s inertial terms).
        self._ff = TwoLoopController(
            "oracle", dt, config=config, offset_limit=offset_limit, params=TwoLoopParams(), name="feedforward"
        )
        self.config = config
        # Only what the design model reads (hashable, the key of the cache of designs).
        self._parts = design_key(config, self._ff.offset_limit)
        self.dt = float(dt)
        self.offset_limit = self._ff.offset_limit
        self.name = name or "oracle_lqg"
        self._payload: float | None = None
        self._started = False
        self._torque_held: float | None = None
        #: Payload (kg) the last action was designed at; for logging.
        self.scheduled_payload: float | None = None

    def design(self, payload: float, pose: float = 0.0, moving: bool = True) -> LQGDesign:
        """The design used at ``payload`` (kg) and the reference ``pose`` (rad): at the payload rounded
        to ``payload_step`` and the pose to ``pose_step``; with ``rest_encoder_bias_rate`` when the
        reference is not ``moving``."""
        step = self.params.payload_step
        rounded = max(step, round(check_mass(payload) / step) * step)
        at = round(round(float(pose) / self.params.pose_step) * self.params.pose_step, 9)
        params = replace(self.params, theta=at)
        if not moving:
            params = replace(params, encoder_bias_rate=params.rest_encoder_bias_rate)
        return cached_design(self._parts, round(rounded, 9), params)

    def observe_info(self, info: dict[str, Any]) -> None:
        """The env's ``info`` after ``reset`` or ``step``: the true payload (oracle access)."""
        self._payload = check_mass(info["payload"], "info['payload']")

    def reset(self) -> None:
        """Forget the episode."""
        self._started = False

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[NDArray[np.float32], Any]:
        """Action for one observation (stable-baselines3's predictor protocol); see
        :meth:`controllers.two_loop.TwoLoopController.predict`."""
        obs = np.asarray(observation, dtype=float)
        batched = obs.ndim == 2
        size = obs.shape[-1] if obs.ndim in (1, 2) else 0
        if size not in OBS_SIZES or obs.shape not in ((size,), (1, size)):
            raise ValueError(f"observation must have shape (6,), (7,), (1, 6) or (1, 7), got {obs.shape}")
        flat = obs.reshape(size).copy()
        finite = np.isfinite(flat)
        if not (finite.all() or (finite.sum() == size - 1 and np.isnan(flat[2]))):
            raise ValueError(f"observation must be finite (a NaN torque, a dropout, aside), got {observation!r}")
        if size == 7 and flat[6] == 0:
            flat[2] = np.nan
        start = bool(np.any(episode_start)) if episode_start is not None else False
        a = self._act(flat[:OBS_SIZE], start or not self._started)
        action = np.array([a], dtype=np.float32)
        return (action.reshape(1, 1) if batched else action), state

    def _act(self, obs: Array, start: bool) -> float:
        if self._payload is None:
            raise RuntimeError(
                "oracle_lqg needs the env's info: call observe_info(info) after reset and every step "
                "(or wrap the env in controllers.OracleInfo)"
            )
        theta_m, rate, torque, ref, ref_rate, _ = (float(v) for v in obs)
        if start:
            self._started = True
            self._filter = LQGFilter(self.config.link, self.dt)
        mass = self._payload
        ref_accel = self._filter.reference_acceleration(ref_rate, start)
        ff = self._ff.feedforward(ref, ref_rate, ref_accel, mass)
        design = self.design(mass, ref, moving=ref_rate != 0.0 or ref_accel != 0.0)
        rest = (design.gauge_rest, design.compliance)
        feedback = self._filter.feedback(design, rest, theta_m, rate, torque, ref, ref_rate, ref_accel, mass)
        action = min(max((ff + feedback) / self.offset_limit, -1.0), 1.0)
        self._filter.applied(design, action * self.offset_limit - ff)  # beyond the feed-forward, after the clip
        self.scheduled_payload = mass
        return action


__all__ = ["LQGController"]
