"""``flexarm train-rl``: train a stable-baselines3 agent on FlexArm-v1 and score it against open loop.

The whole run is one :class:`TrainConfig` (CleanRL style): its fields *are* the command's
arguments (``--field-name``, generated from the dataclass with the help text of its docstring),
and it is written to ``OUT/train_config.json`` (and ``OUT/config.json`` with versions and commit).
The agent acts through the servo command offset (``control_mode="motor_position"``) at
``1 / (sensors.dt · frame_skip)`` (100 Hz by default), trains and is scored on the same env
(the env's own action scaling and 45 N·m strain limit unless ``--offset-limit`` says otherwise),
and sees the observation of :mod:`controllers.rl` (``--obs hidden|estimated|oracle``). By default
it trains on :class:`controllers.rl_vec_env.FlexArmVecEnv`, the native vector env.

Each seed of ``--seeds`` is one training run; with several seeds each writes to ``OUT/seed_<s>``
and ``OUT/seeds.csv`` / ``OUT/seeds_summary.json`` give the mean and the 95 % confidence interval
over seeds (Student's t; three seeds are too few for a bootstrap). A run writes:

- ``final_model.zip`` and ``best_model.zip`` (best periodic evaluation), each with the JSON that
  :class:`controllers.rl.RLPolicy` needs to score it (``rl:OUT/best_model.zip``);
- ``evaluations.csv``: the periodic evaluations (mean and std of the episode reward);
- ``score.csv``: the best and final models and open loop (action 0) on fixed-seed episodes
  (:func:`benchmarks.rollout.run_episode`): mean and RMS tip error ``|θt − θref|`` (rad), episode
  reward, peak base torque (N·m), failures;
- ``timing.json``: training steps, wall time (s) and steps/s.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys
import time
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmarks.stats import mean_t_ci

VEC_ENVS = ("native", "dummy", "subproc")
SCORE_METRICS = ("tip_error_mean", "tip_error_rms", "reward", "peak_torque", "failed")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on, top to bottom.

    Parameters
    ----------
    algo : str
        ``ppo`` or ``sac``.
    steps : int
        Training env steps (control steps, summed over the vectorized envs).
    seeds : tuple of int
        One training run per seed: the agent's (torch, numpy) and the training envs' (env ``i``
        gets ``seed + i``).
    obs : str
        Observation variant of :mod:`controllers.rl`: ``hidden``, ``estimated`` or ``oracle``.
    estimator : str
        Estimator of :func:`estimators.available` for ``--obs estimated`` (ignored otherwise).
    out : str
        Output directory.
    preset : str
        The env's tier, ``paper``, ``rig`` or ``hard``, or a comma list of tiers (``rig,hard``): the
        training envs are split evenly between them (native vec env only), and evaluation and
        scoring run every tier.
    scenario : str
        Training and scoring scenario (``mix``: pick_and_place, exp1 or exp2 per episode, random payload).
    frame_skip : int
        Sensor samples (1 ms each) per control step: 10 gives 100 Hz.
    offset_limit : float, optional
        Servo offset at ``|a| = 1`` (rad); by default the env's. 0.02 was this trainer's scaling
        before the env's default changed, 0.1 the env's old default.
    reward_tracking, reward_vibration, reward_effort : float
        Weights of the env's reward terms (tip error, deflection rate, action).
    termination_penalty : float
        Subtracted from the training reward of a step that ends the episode at the strain limit
        (or a non-finite state). The env's rewards are all negative, so without it breaking the
        beam early would pay; with 100 it costs more than any continuation (the discounted
        cost of ~100 steps of open-loop tracking error). Evaluation picks the best model with
        it too; scores report the env's own reward and the failures.
    noise : bool
        Sensor noise on (as on the rig).
    n_envs : int
        Vectorized training envs.
    vec_env : str
        ``native`` (the vector env, one process), ``dummy`` (single envs, one process) or
        ``subproc`` (single envs, one process each).
    net_arch : tuple of int
        Hidden layers of the policy and value MLPs (64 64 keeps the saved model ~100 kB).
    learning_rate : float
        Adam step size.
    gamma : float
        Discount (0.99: a horizon of ~1 s at 100 Hz).
    ppo_n_steps : int
        PPO rollout length per env (the rollout holds n_envs × ppo_n_steps steps).
    ppo_batch_size : int
        PPO minibatch size.
    ppo_n_epochs : int
        PPO epochs per update.
    ppo_gae_lambda : float
        PPO's GAE lambda.
    ppo_clip_range : float
        PPO's clip range.
    ppo_ent_coef : float
        PPO's entropy coefficient.
    ppo_log_std_init : float
        Initial log standard deviation of PPO's Gaussian policy (-1.5: std 0.22).
    sac_buffer_size : int
        SAC replay buffer size.
    sac_batch_size : int
        SAC minibatch size.
    sac_learning_starts : int
        SAC warm-up steps.
    eval_freq : int
        Periodic evaluation every this many training steps (summed over envs).
    eval_episodes : int
        Episodes per periodic evaluation (the same seeds every time).
    eval_seed : int
        Seed of the evaluation episodes.
    score_episodes : int
        Fixed-seed episodes of the final score, on each tier.
    score_seed : int
        Seed of the first scoring episode (episode k uses score_seed + k).
    torch_threads : int
        torch CPU threads (1: the machine is shared).
    progress : bool
        Show a progress bar (tqdm).
    """

    algo: str = "ppo"
    steps: int = 200_000
    seeds: tuple[int, ...] = (0,)
    obs: str = "hidden"
    estimator: str = "algebraic"
    out: str = "runs/train_rl"
    # environment
    preset: str = "paper"
    scenario: str = "mix"
    frame_skip: int = 10
    offset_limit: float | None = None
    reward_tracking: float = 1.0
    reward_vibration: float = 0.1
    reward_effort: float = 0.01
    termination_penalty: float = 100.0
    noise: bool = True
    # vectorization
    n_envs: int = 16
    vec_env: str = "native"
    # algorithm
    net_arch: tuple[int, ...] = (64, 64)
    learning_rate: float = 3e-4
    gamma: float = 0.99
    ppo_n_steps: int = 128
    ppo_batch_size: int = 256
    ppo_n_epochs: int = 10
    ppo_gae_lambda: float = 0.95
    ppo_clip_range: float = 0.2
    ppo_ent_coef: float = 0.0
    ppo_log_std_init: float = -1.5
    sac_buffer_size: int = 100_000
    sac_batch_size: int = 256
    sac_learning_starts: int = 2_000
    # evaluation and scoring
    eval_freq: int = 20_000
    eval_episodes: int = 2
    eval_seed: int = 10_000
    score_episodes: int = 5
    score_seed: int = 1_000
    torch_threads: int = 1
    progress: bool = True

    def __post_init__(self) -> None:
        from controllers.rl import ALGOS, OBS_VARIANTS
        from flexarm_env import presets

        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        if self.obs not in OBS_VARIANTS:
            raise ValueError(f"obs must be one of {OBS_VARIANTS}, got {self.obs!r}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {self.vec_env!r}")
        object.__setattr__(self, "preset", ",".join(presets.parse(self.preset)))
        for name in (
            "steps",
            "frame_skip",
            "n_envs",
            "ppo_n_steps",
            "ppo_batch_size",
            "ppo_n_epochs",
            "sac_buffer_size",
            "sac_batch_size",
            "eval_freq",
            "eval_episodes",
            "score_episodes",
            "torch_threads",
        ):
            _check_whole(getattr(self, name), name, 1)
        for name in ("sac_learning_starts", "eval_seed", "score_seed"):
            _check_whole(getattr(self, name), name, 0)
        seeds = tuple(self.seeds) if isinstance(self.seeds, (list, tuple)) else (self.seeds,)
        if not seeds:
            raise ValueError("seeds must name at least one seed")
        for seed in seeds:
            _check_whole(seed, "each seed", 0)
        if len(set(seeds)) != len(seeds):
            raise ValueError(f"seeds must differ, got {self.seeds!r}")
        object.__setattr__(self, "seeds", tuple(int(s) for s in seeds))
        for name in ("learning_rate", "ppo_gae_lambda", "ppo_clip_range"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        for name in ("reward_tracking", "reward_vibration", "reward_effort", "termination_penalty", "ppo_ent_coef"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not math.isfinite(self.ppo_log_std_init):
            raise ValueError(f"ppo_log_std_init must be finite, got {self.ppo_log_std_init!r}")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")
        if not self.net_arch or any(isinstance(n, bool) or int(n) != n or n < 1 for n in self.net_arch):
            raise ValueError(f"net_arch must be whole layer sizes >= 1, got {self.net_arch!r}")
        object.__setattr__(self, "net_arch", tuple(int(n) for n in self.net_arch))
        if self.algo == "ppo" and self.n_envs * self.ppo_n_steps < 2:
            raise ValueError(f"PPO needs n_envs × ppo_n_steps >= 2, got {self.n_envs} × {self.ppo_n_steps}")
        if self.obs == "estimated":
            import estimators

            estimators.make(self.estimator)  # ValueError naming an unknown name
        tiers = self.presets
        if len(tiers) > 1 and self.vec_env != "native":
            raise ValueError(f"a mix of tiers ({self.preset}) trains on vec_env='native', got {self.vec_env!r}")
        if self.n_envs % len(tiers):
            raise ValueError(f"n_envs must be a multiple of the {len(tiers)} tiers {self.preset}, got {self.n_envs}")
        scales = {tier: self.env_config(tier).offset_limit for tier in tiers}  # each tier's own checks
        if len(set(scales.values())) > 1:
            raise ValueError(f"the tiers of a mix must share the action scale (offset_limit), got {scales}")

    @property
    def presets(self) -> tuple[str, ...]:
        """The tiers trained, evaluated and scored on, in order."""
        return tuple(self.preset.split(","))

    @property
    def estimator_name(self) -> str | None:
        """The estimator actually used (None unless ``obs == "estimated"``)."""
        return self.estimator if self.obs == "estimated" else None

    def env_kwargs(self, preset: str | None = None) -> dict[str, Any]:
        """Keyword arguments of ``gym.make("FlexArm-v1", ...)``, for training, evaluation and scoring alike.

        ``preset`` picks one tier of a mix (default: ``self.preset``, all of them, which only the
        native vec env takes).
        """
        from flexarm_env.params import RewardParams

        kwargs: dict[str, Any] = {
            "preset": self.preset if preset is None else preset,
            "scenario": self.scenario,
            "control_mode": "motor_position",
            "frame_skip": self.frame_skip,
            "noise": self.noise,
            "reward_weights": RewardParams(self.reward_tracking, self.reward_vibration, self.reward_effort),
        }
        if self.offset_limit is not None:
            kwargs["offset_limit"] = self.offset_limit
        return kwargs

    def env_config(self, preset: str | None = None) -> Any:
        """The validated :class:`flexarm_env.config.EnvConfig` of tier ``preset`` (default the first)."""
        from flexarm_env.presets import build_config

        kwargs = self.env_kwargs(self.presets[0] if preset is None else preset)
        return build_config(preset=kwargs.pop("preset"), **kwargs)

    @property
    def action_scale(self) -> float:
        """The servo offset at ``|a| = 1`` (rad) of the env trained on."""
        return float(self.env_config().offset_limit)


def _check_whole(value: Any, name: str, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be a whole number >= {low}, got {value!r}")


# ---------------------------------------------------------------------- envs
def make_env(config: TrainConfig) -> Any:
    """One FlexArm-v1 env with the policy's observation and training reward (:func:`controllers.rl.wrap_env`)."""
    import gymnasium as gym

    import flexarm_env  # noqa: F401  (registers FlexArm-v1)
    from controllers.rl import wrap_env

    env = gym.make("FlexArm-v1", **config.env_kwargs())
    return wrap_env(env, config.obs, config.estimator_name, config.termination_penalty)


def make_vec_env(config: TrainConfig, n_envs: int, seed: int) -> Any:
    """``n_envs`` training (or evaluation) envs of ``config.vec_env``, with SB3's episode statistics."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if config.vec_env == "native":
        from controllers.rl_vec_env import FlexArmVecEnv

        base = FlexArmVecEnv(
            n_envs, config.obs, config.estimator_name, config.termination_penalty, **config.env_kwargs()
        )
        venv = VecMonitor(base)
        venv.seed(seed)
        return venv
    vec_cls = SubprocVecEnv if config.vec_env == "subproc" else DummyVecEnv
    return sb3_make_vec_env(make_env, n_envs=n_envs, seed=seed, vec_env_cls=vec_cls, env_kwargs={"config": config})


# ---------------------------------------------------------------------- scoring
def score_episode(predictor: Any, config: TrainConfig, seed: int, preset: str | None = None) -> dict[str, float]:
    """Run ``predictor`` (SB3 predictor protocol, the env's raw observation) on one scoring episode.

    ``preset`` is the tier of a mix to score on (default the first).

    Returns
    -------
    dict
        ``tip_error_mean`` and ``tip_error_rms`` (rad, ``θt − θref``), ``reward`` (the env's, summed),
        ``peak_torque`` (N·m, true base torque), ``steps`` and ``failed`` (0 or 1).
    """
    import gymnasium as gym
    import numpy as np

    import flexarm_env  # noqa: F401
    from benchmarks.rollout import run_episode

    env = gym.make("FlexArm-v1", **config.env_kwargs(config.presets[0] if preset is None else preset))
    scale = config.action_scale
    limit = getattr(predictor, "offset_limit", scale)
    if not math.isclose(limit, scale):
        raise ValueError(f"predictor offset_limit {limit!r} rad differs from the env's {scale!r} rad")
    episode = run_episode(predictor, env, seed=seed)
    env.close()
    e = episode.tip_error[1:]
    return {
        "tip_error_mean": float(np.mean(np.abs(e))),
        "tip_error_rms": float(np.sqrt(np.mean(e**2))),
        "reward": episode.total_reward,
        "peak_torque": float(np.max(np.abs(episode.torque[1:]))),
        "steps": episode.steps,
        "failed": int(episode.meta["terminated"]),
    }


class ZeroAction:
    """Open loop as a predictor: action 0 (the servo follows the reference, no compensation)."""

    name = "open_loop"

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[Any, Any]:
        """Action 0 of shape (1,) (SB3 predictor protocol)."""
        import numpy as np

        return np.zeros(1, dtype=np.float32), state


# ---------------------------------------------------------------------- training
def build_model(config: TrainConfig, env: Any, seed: int) -> Any:
    """The SB3 model of ``config`` on the vectorized ``env``, seeded with ``seed``."""
    from stable_baselines3 import PPO, SAC

    net = list(config.net_arch)
    if config.algo == "ppo":
        return PPO(
            "MlpPolicy",
            env,
            learning_rate=config.learning_rate,
            n_steps=config.ppo_n_steps,
            batch_size=config.ppo_batch_size,
            n_epochs=config.ppo_n_epochs,
            gamma=config.gamma,
            gae_lambda=config.ppo_gae_lambda,
            clip_range=config.ppo_clip_range,
            ent_coef=config.ppo_ent_coef,
            policy_kwargs={"net_arch": {"pi": net, "vf": net}, "log_std_init": config.ppo_log_std_init},
            seed=seed,
            device="cpu",
            verbose=0,
        )
    return SAC(
        "MlpPolicy",
        env,
        learning_rate=config.learning_rate,
        buffer_size=config.sac_buffer_size,
        batch_size=config.sac_batch_size,
        learning_starts=config.sac_learning_starts,
        gamma=config.gamma,
        policy_kwargs={"net_arch": net},
        seed=seed,
        device="cpu",
        verbose=0,
    )


def _callbacks(config: TrainConfig, out: Path, eval_env: Any, seed: int) -> list[Any]:
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
    from tqdm.auto import tqdm

    class SeededEvalCallback(EvalCallback):
        """EvalCallback on the same episodes every time (the eval env is reseeded before each)."""

        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.seed(config.eval_seed)
            return super()._on_step()

    class ProgressBar(BaseCallback):
        """A tqdm bar over training steps (SB3's own bar needs rich, not a dependency here)."""

        def _on_training_start(self) -> None:
            self.bar = tqdm(
                total=config.steps,
                unit="step",
                desc=f"train {config.algo}/{config.obs} seed {seed}",
                file=sys.stderr,
                dynamic_ncols=True,
                mininterval=0.5 if sys.stderr.isatty() else 30.0,
            )

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    callbacks: list[Any] = [
        SeededEvalCallback(
            eval_env,
            n_eval_episodes=config.eval_episodes,
            eval_freq=max(1, config.eval_freq // config.n_envs),
            best_model_save_path=str(out),
            log_path=str(out),
            deterministic=True,
            verbose=0,
        )
    ]
    if config.progress:
        callbacks.append(ProgressBar())
    return callbacks


def _evaluations_rows(out: Path) -> list[dict[str, Any]]:
    import numpy as np

    path = out / "evaluations.npz"
    if not path.exists():
        return []
    data = np.load(path)
    rows = []
    for steps, rewards, lengths in zip(data["timesteps"], data["results"], data["ep_lengths"]):
        rows.append(
            {
                "steps": int(steps),
                "reward_mean": float(np.mean(rewards)),
                "reward_std": float(np.std(rewards)),
                "length_mean": float(np.mean(lengths)),
            }
        )
    return rows


def run_dirs(config: TrainConfig) -> dict[int, Path]:
    """Each seed's output directory: ``out`` for a single seed, ``out/seed_<s>`` for several."""
    out = Path(config.out)
    if len(config.seeds) == 1:
        return {config.seeds[0]: out}
    return {s: out / f"seed_{s}" for s in config.seeds}


def train_seed(config: TrainConfig, seed: int, out: Path) -> dict[str, Any]:
    """Train one seed, save, score; return its timing, score rows and summary (also written to ``out``)."""
    import numpy as np
    import torch

    from benchmarks.runinfo import write_config, write_csv
    from controllers.rl import RLPolicy, save_metadata

    out.mkdir(parents=True, exist_ok=True)
    settings = {**dataclasses.asdict(config), "seed": seed}
    (out / "train_config.json").write_text(json.dumps(settings, indent=2) + "\n")
    write_config(out, settings, train_config=settings)
    torch.set_num_threads(config.torch_threads)

    env = make_vec_env(config, config.n_envs, seed)
    eval_env = make_vec_env(config, len(config.presets), config.eval_seed)  # one arm per tier
    model = build_model(config, env, seed)
    command = " ".join(["flexarm", *sys.argv[1:]]) if sys.argv and "train-rl" in sys.argv else None
    meta = {
        "algo": config.algo,
        "obs": config.obs,
        "estimator": config.estimator_name,
        "dt": float(env.get_attr("dt")[0]),
        "offset_limit": config.action_scale,
        "frame_skip": config.frame_skip,
        "preset": config.preset,
        "scenario": config.scenario,
        "seed": seed,
        "steps": config.steps,
        "command": command,
        "train_config": settings,
    }

    start = time.perf_counter()
    model.learn(total_timesteps=config.steps, callback=_callbacks(config, out, eval_env, seed))
    wall = time.perf_counter() - start
    env.close()
    eval_env.close()
    model.save(out / "final_model.zip")
    save_metadata(out / "final_model.zip", **meta, model="final", wall_time_s=wall)
    if not (out / "best_model.zip").exists():  # no evaluation happened: the final model is the best known
        model.save(out / "best_model.zip")
    save_metadata(out / "best_model.zip", **meta, model="best periodic evaluation", wall_time_s=wall)
    timing = {
        "steps": int(model.num_timesteps),
        "wall_time_s": wall,
        "steps_per_s": model.num_timesteps / wall,
        "n_envs": config.n_envs,
        "vec_env": config.vec_env,
        "model_bytes": (out / "best_model.zip").stat().st_size,
    }
    (out / "timing.json").write_text(json.dumps(timing, indent=2) + "\n")
    write_csv(out / "evaluations.csv", _evaluations_rows(out), ["steps", "reward_mean", "reward_std", "length_mean"])

    rows = []
    predictors = {
        "open_loop": ZeroAction(),
        "best_model": RLPolicy(out / "best_model.zip", offset_limit=config.action_scale),
        "final_model": RLPolicy(out / "final_model.zip", offset_limit=config.action_scale),
    }
    for name, predictor in predictors.items():
        for tier in config.presets:
            for k in range(config.score_episodes):
                episode_seed = config.score_seed + k
                score = score_episode(predictor, config, episode_seed, tier)
                rows.append({"policy": name, "preset": tier, "seed": episode_seed, **score})
    write_csv(out / "score.csv", rows)
    summary = {
        name: {
            key: float(np.mean(np.array([r[key] for r in rows if r["policy"] == name], dtype=float)))
            for key in SCORE_METRICS
        }
        for name in predictors
    }
    (out / "score_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return {"seed": seed, "out": str(out), "timing": timing, "summary": summary}


def summarise_seeds(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per policy and score metric: the mean over seeds and its 95 % confidence interval; the total wall time."""
    policies = list(results[0]["summary"])
    summary: dict[str, Any] = {}
    for policy in policies:
        summary[policy] = {}
        for key in SCORE_METRICS:
            ci = mean_t_ci([r["summary"][policy][key] for r in results])
            mean, low, high = ci.value, ci.low, ci.high
            summary[policy][key] = {"mean": mean, "ci95": [low, high]}
    steps_per_s = [r["timing"]["steps_per_s"] for r in results]
    return {
        "seeds": [r["seed"] for r in results],
        "policies": summary,
        "wall_time_s": float(sum(r["timing"]["wall_time_s"] for r in results)),
        "steps_per_s": {"mean": float(sum(steps_per_s) / len(steps_per_s))},
    }


def train(config: TrainConfig) -> dict[str, Any]:
    """Train and score every seed of ``config``; with several, also write the summary over seeds.

    Returns
    -------
    dict
        ``runs`` (one result of :func:`train_seed` per seed) and, for several seeds, ``seeds_summary``;
        for a single seed also its ``timing`` and ``summary`` at the top level.
    """
    from benchmarks.runinfo import write_config, write_csv

    runs = [train_seed(config, seed, out) for seed, out in run_dirs(config).items()]
    result: dict[str, Any] = {"runs": runs}
    if len(runs) == 1:
        result.update(timing=runs[0]["timing"], summary=runs[0]["summary"])
        return result
    out = Path(config.out)
    rows = [{"seed": r["seed"], "policy": p, **values} for r in runs for p, values in r["summary"].items()]
    write_csv(out / "seeds.csv", rows)
    summary = summarise_seeds(runs)
    (out / "seeds_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_config(out, dataclasses.asdict(config), seeds_summary=summary)
    result["seeds_summary"] = summary
    return result


# ---------------------------------------------------------------------- scores in the vibration benchmark
def vibration_scores(
    summary_csv: str | Path,
    specs: list[str],
    metrics: tuple[str, ...] = ("steady_error", "itae"),
    tidy_csv: str | Path | None = None,
) -> list[dict[str, Any]]:
    """Normalized scores ``(open_loop − c) / (open_loop − oracle)`` of controllers in a ``flexarm vibration`` run.

    Read from its ``vibration_summary.csv`` (medians over seeds and moves, as its own table of the
    oracle's share). The oracle is, per scenario and metric, the better of the oracles the run has
    (:data:`benchmarks.vibration.ORACLES`), picked as ``flexarm vibration`` picks it
    (:func:`benchmarks.vibration.best_oracle`: the lower median over seeds of each episode's mean
    over its moves, read from the run's tidy ``vibration.csv``). The controllers of ``specs`` (e.g.
    one RL policy per training seed) give the mean and the 95 % confidence interval over them
    (Student's t).

    Parameters
    ----------
    summary_csv : str or Path
        The run's ``vibration_summary.csv``, of one tier.
    specs : list of str
        The controllers scored.
    metrics : tuple of str
        The metrics scored, of :data:`benchmarks.vibration.METRICS`.
    tidy_csv : str or Path, optional
        The run's ``vibration.csv`` (default: the one beside ``summary_csv``).

    Returns
    -------
    list of dict
        Per scenario and metric: ``open_loop`` and ``oracle`` medians, ``reference`` (which oracle),
        ``scores`` (one per spec), ``mean``, ``ci95_low``, ``ci95_high``, and ``oracle_2x`` (the
        oracle at least 2× better than open loop: where the score is well conditioned; the vibration
        table shows n/a elsewhere).

    Raises
    ------
    ValueError
        When open loop, ``oracle`` or a spec is not in the summary, the summary has more than one
        tier, or a cell has no oracle's values in ``tidy_csv``.
    """
    from benchmarks.vibration import ORACLES, best_oracle, per_seed

    rows = _read_csv(summary_csv)
    tiers = sorted({r.get("preset") or "paper" for r in rows})
    if len(tiers) > 1:
        raise ValueError(f"{str(summary_csv)!r} has the tiers {tiers}; score one tier at a time")
    median = {(r["scenario"], r["controller"], r["metric"]): float(r["median"]) for r in rows}
    missing = [c for c in ("open_loop", "oracle", *specs) if not any(k[1] == c for k in median)]
    if missing:
        raise ValueError(f"controllers {missing} are not in {str(summary_csv)!r}")
    tidy = Path(summary_csv).with_name("vibration.csv") if tidy_csv is None else Path(tidy_csv)
    values = per_seed(_read_csv(tidy), metrics)
    out = []
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        for metric in metrics:
            ref = best_oracle({o: values.get((tiers[0], scenario, o, metric), {}) for o in ORACLES})
            if ref is None:
                raise ValueError(f"no oracle's values for {scenario} {metric} in {str(tidy)!r}")
            ol, orc = median[(scenario, "open_loop", metric)], median[(scenario, ref, metric)]
            scores = [(ol - median[(scenario, c, metric)]) / (ol - orc) for c in specs]
            ci = mean_t_ci(scores)
            mean, low, high = ci.value, ci.low, ci.high
            out.append(
                {
                    "scenario": scenario,
                    "metric": metric,
                    "open_loop": ol,
                    "oracle": orc,
                    "reference": ref,
                    "oracle_2x": ol >= 2.0 * orc,
                    "scores": scores,
                    "mean": mean,
                    "ci95_low": low,
                    "ci95_high": high,
                }
            )
    return out


def _read_csv(path: str | Path) -> list[dict[str, str]]:
    """The rows of the CSV file at ``path``, as strings by column."""
    import csv

    with Path(path).open() as f:
        return list(csv.DictReader(f))


def format_scores(scores: list[dict[str, Any]]) -> str:
    """The normalized scores as a Markdown table: mean [95 % CI] and each controller's."""
    lines = ["| scenario | metric | mean [95 % CI] | per controller | oracle ≥ 2× better |", "|---|---|---|---|---|"]
    for s in scores:
        each = ", ".join(f"{v:.2f}" for v in s["scores"])
        ci = f" [{s['ci95_low']:.2f}, {s['ci95_high']:.2f}]" if math.isfinite(s["ci95_low"]) else ""
        lines.append(f"| {s['scenario']} | {s['metric']} | {s['mean']:.2f}{ci} | {each} | {s['oracle_2x']} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------- CLI, generated from TrainConfig
def field_help() -> dict[str, str]:
    """Each field's description from :class:`TrainConfig`'s numpydoc Parameters section."""
    doc = TrainConfig.__doc__ or ""
    section = doc.split("Parameters\n    ----------\n", 1)[1]
    out: dict[str, str] = {}
    names: list[str] = []
    for line in section.splitlines():
        header = re.match(r"^    (\w+(?:, \w+)*) : ", line)
        if header:
            names = header.group(1).split(", ")
            for name in names:
                out[name] = ""
        elif line.startswith("        ") and names:
            for name in names:
                out[name] = (out[name] + " " + line.strip()).strip()
    # plain text for the terminal: ``x`` and :role:`x` become x
    return {k: re.sub(r"(?::\w+:)?`+([^`]+)`+", r"\1", v) for k, v in out.items()}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One ``--field-name`` argument per :class:`TrainConfig` field: its type, default and docstring help."""
    hints = typing.get_type_hints(TrainConfig)
    helps = field_help()
    for f in dataclasses.fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        kind = hints[f.name]
        text = helps.get(f.name, "").replace("%", "%%")
        if kind is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default, help=text)
            continue
        default_text = " ".join(map(str, f.default)) if isinstance(f.default, tuple) else f.default
        text += f" (default: {default_text})"
        if typing.get_origin(kind) is tuple:
            element = typing.get_args(kind)[0]
            parser.add_argument(flag, type=element, nargs="+", default=f.default, metavar="N", help=text)
        else:
            options = [a for a in typing.get_args(kind) if a is not type(None)] or [kind]
            parser.add_argument(flag, type=options[0], default=f.default, help=text)


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The :class:`TrainConfig` of parsed ``train-rl`` arguments (ValueError names a bad value)."""
    values: dict[str, Any] = {}
    for f in dataclasses.fields(TrainConfig):
        value = getattr(args, f.name)
        values[f.name] = tuple(value) if isinstance(value, list) else (str(value) if f.name == "out" else value)
    return TrainConfig(**values)


def run(args: argparse.Namespace) -> int:
    """Run ``flexarm train-rl``; a bad value prints one line naming it and returns 2."""
    try:
        config = config_from_args(args)
    except ValueError as err:
        print(f"flexarm train-rl: error: {err}", file=sys.stderr)
        return 2
    result = train(config)
    for r in result["runs"]:
        t = r["timing"]
        print(
            f"seed {r['seed']}: trained {t['steps']} steps in {t['wall_time_s']:.1f} s ({t['steps_per_s']:.0f} "
            f"steps/s); model {t['model_bytes'] / 1024:.0f} kB in {r['out']}"
        )
        print("policy        tip error mean (mrad)  rms (mrad)  reward   peak torque (N·m)  failed")
        for name, s in r["summary"].items():
            print(
                f"{name:12s}  {1e3 * s['tip_error_mean']:21.3f}  {1e3 * s['tip_error_rms']:10.3f}  "
                f"{s['reward']:7.1f}  {s['peak_torque']:17.1f}  {s['failed']:.2f}"
            )
    if "seeds_summary" in result:
        s = result["seeds_summary"]
        print(f"over seeds {s['seeds']} (mean [95 % CI]), {s['wall_time_s']:.0f} s of training in all:")
        for name, metrics in s["policies"].items():
            m = metrics["tip_error_mean"]
            low, high = (1e3 * v for v in m["ci95"])
            print(f"{name:12s}  tip error mean {1e3 * m['mean']:.3f} [{low:.3f}, {high:.3f}] mrad")
    return 0
