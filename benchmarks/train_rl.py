"""``flexarm train-rl``: train a stable-baselines3 agent on FlexArm-v0 and score it against open loop.

The whole run is one :class:`TrainConfig` (CleanRL style), written to ``OUT/train_config.json``
(and ``OUT/config.json`` with versions and commit). The agent acts through the servo command
offset (``control_mode="motor_position"``) at ``1 / (sensors.dt · frame_skip)`` (100 Hz by
default) on ``pick_and_place`` episodes with random grasped masses, and sees the observation of
:mod:`controllers.rl` (``--obs hidden|estimated|oracle``). The run writes:

- ``final_model.zip`` and ``best_model.zip`` (best periodic evaluation), each with the JSON that
  :class:`controllers.rl.RLPolicy` needs to score it (``rl:OUT/best_model.zip``);
- ``evaluations.csv``: the periodic evaluations (mean and std of the episode reward);
- ``score.csv``: the best model and open loop (action 0) on fixed-seed episodes: mean and RMS tip
  error ``|θt − θref|`` (rad), episode reward, peak coupling torque (N·m), failures;
- ``timing.json``: training steps, wall time (s) and steps/s.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

VEC_ENVS = ("dummy", "subproc")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on, top to bottom.

    Parameters
    ----------
    algo : str
        ``"ppo"`` or ``"sac"``.
    steps : int
        Training environment steps (control steps, summed over the vectorized envs).
    seed : int
        Seed of the agent (torch, numpy) and of the training envs (env ``i`` gets ``seed + i``).
    obs : str
        Observation variant of :mod:`controllers.rl`: ``hidden``, ``estimated``, ``oracle``.
    estimator : str
        Estimator of :func:`estimators.available` for ``obs="estimated"`` (ignored otherwise).
    out : str
        Output directory.
    scenario : str
        Training and scoring scenario.
    frame_skip : int
        Sensor samples (1 ms each) per control step: 10 gives 100 Hz.
    offset_limit : float
        Servo offset at ``|a| = 1`` (rad). 0.02 rad covers the largest static sag to compensate
        (``m g l cos θ / c`` ≈ 12 mrad for 2.93 kg near horizontal) with room for vibration
        damping, while keeping exploration noise small: the beam's damping ratio is 0.002, so
        white noise on the command pumps its mode, and a full-scale jump of 0.1 rad (the env's
        default) would load the beam by ``c · 0.1`` ≈ 250 N·m, far past the 45 N·m strain limit.
    train_strain_limit : float
        Strain limit (N·m) of the *training* envs. Even 2 mrad of random command noise trips
        the env's 45 N·m limit within an episode through the lightly damped mode, and with
        all-negative rewards an early termination would be a reward; so training runs with a
        loose limit and the vibration term of the reward, while evaluation and scoring use the
        env's 45 N·m.
    reward_tracking, reward_vibration, reward_effort : float
        :class:`flexarm_env.env.RewardParams` weights (tip error, deflection rate, action).
    noise : bool
        Sensor noise on (as on the rig).
    n_envs : int
        Vectorized training envs.
    vec_env : str
        ``"dummy"`` (one process) or ``"subproc"`` (one process per env).
    net_arch : tuple of int
        Hidden layers of the policy and value MLPs (64x64 keeps the saved model ~100 kB).
    learning_rate, gamma : float
        Adam step size and discount (0.99: a horizon of ~1 s at 100 Hz).
    ppo_n_steps, ppo_batch_size, ppo_n_epochs : int
        PPO rollout length per env, minibatch size, epochs per update.
    ppo_gae_lambda, ppo_clip_range, ppo_ent_coef : float
        PPO's GAE λ, clip range and entropy coefficient.
    ppo_log_std_init : float
        Initial log standard deviation of PPO's Gaussian policy (−1.5: std 0.22).
    sac_buffer_size, sac_batch_size, sac_learning_starts : int
        SAC replay buffer size, minibatch size and warm-up steps.
    eval_freq : int
        Periodic evaluation every this many training steps (summed over envs).
    eval_episodes : int
        Episodes per periodic evaluation (the same seeds every time).
    eval_seed : int
        Seed of the evaluation episodes.
    score_episodes : int
        Fixed-seed episodes of the final score (best model against open loop).
    score_seed : int
        Seed of the first scoring episode (episode ``k`` uses ``score_seed + k``).
    torch_threads : int
        torch CPU threads (1: the machine is shared).
    progress : bool
        Show a progress bar (tqdm).
    """

    algo: str = "ppo"
    steps: int = 200_000
    seed: int = 0
    obs: str = "hidden"
    estimator: str = "algebraic"
    out: str = "runs/train_rl"
    # environment
    scenario: str = "pick_and_place"
    frame_skip: int = 10
    offset_limit: float = 0.02
    train_strain_limit: float = 1000.0
    reward_tracking: float = 1.0
    reward_vibration: float = 0.1
    reward_effort: float = 0.01
    noise: bool = True
    # vectorization
    n_envs: int = 2
    vec_env: str = "dummy"
    # algorithm
    net_arch: tuple[int, ...] = (64, 64)
    learning_rate: float = 3e-4
    gamma: float = 0.99
    ppo_n_steps: int = 1024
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

        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        if self.obs not in OBS_VARIANTS:
            raise ValueError(f"obs must be one of {OBS_VARIANTS}, got {self.obs!r}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {self.vec_env!r}")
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
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
        for name in ("offset_limit", "train_strain_limit", "learning_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")
        if not self.net_arch or any(int(n) != n or n < 1 for n in self.net_arch):
            raise ValueError(f"net_arch must be whole layer sizes >= 1, got {self.net_arch!r}")
        if self.obs == "estimated":
            import estimators

            if self.estimator not in estimators.available():
                raise ValueError(f"unknown estimator {self.estimator!r}; choose one of {estimators.available()}")

    @property
    def estimator_name(self) -> str | None:
        """The estimator actually used (None unless ``obs == "estimated"``)."""
        return self.estimator if self.obs == "estimated" else None

    def env_kwargs(self, strain_limit: float | None = None) -> dict[str, Any]:
        """Keyword arguments of ``gym.make("FlexArm-v0", ...)`` (the env's 45 N·m limit by default)."""
        from flexarm_env.env import RewardParams

        kwargs: dict[str, Any] = {
            "scenario": self.scenario,
            "control_mode": "motor_position",
            "frame_skip": self.frame_skip,
            "offset_limit": self.offset_limit,
            "noise": self.noise,
            "reward_weights": RewardParams(self.reward_tracking, self.reward_vibration, self.reward_effort),
        }
        if strain_limit is not None:
            kwargs["strain_limit"] = strain_limit
        return kwargs


def make_env(config: TrainConfig, strain_limit: float | None = None) -> Any:
    """One FlexArm-v0 env seen through the policy's observation (:func:`controllers.rl.wrap_env`)."""
    import gymnasium as gym

    import flexarm_env  # noqa: F401  (registers FlexArm-v0)
    from controllers.rl import wrap_env

    env = gym.make("FlexArm-v0", **config.env_kwargs(strain_limit))
    return wrap_env(env, config.obs, config.estimator_name)


def _make_training_env(config: TrainConfig) -> Any:
    return make_env(config, config.train_strain_limit)


def _make_eval_env(config: TrainConfig) -> Any:
    return make_env(config)


def score_episode(predictor: Any, config: TrainConfig, seed: int) -> dict[str, float]:
    """Run ``predictor`` (SB3 predictor protocol, env's raw observation) on one scoring episode.

    Returns
    -------
    dict
        ``tip_error_mean`` and ``tip_error_rms`` (rad, ``θt − θref``), ``reward`` (the env's, summed),
        ``peak_torque`` (N·m, true coupling torque), ``steps`` and ``failed`` (0 or 1).
    """
    import gymnasium as gym
    import numpy as np

    import flexarm_env  # noqa: F401

    env = gym.make("FlexArm-v0", **config.env_kwargs())
    limit = getattr(predictor, "offset_limit", config.offset_limit)
    if not math.isclose(limit, config.offset_limit):
        raise ValueError(f"predictor offset_limit {limit!r} rad differs from the env's {config.offset_limit!r} rad")
    obs, info = env.reset(seed=seed)
    if hasattr(predictor, "reset"):
        predictor.reset()
    observe = getattr(predictor, "observe_info", None)
    errors, total, peak, start, failed = [], 0.0, 0.0, True, False
    while True:
        if observe is not None:
            observe(info)
        action, _ = predictor.predict(obs, episode_start=np.array([start]), deterministic=True)
        start = False
        obs, reward, terminated, truncated, info = env.step(action)
        errors.append(info["theta_t"] - float(obs[3]))
        total += reward
        peak = max(peak, abs(info["torque_true"]))
        if terminated or truncated:
            failed = bool(terminated)
            break
    env.close()
    e = np.asarray(errors)
    return {
        "tip_error_mean": float(np.mean(np.abs(e))),
        "tip_error_rms": float(np.sqrt(np.mean(e**2))),
        "reward": float(total),
        "peak_torque": float(peak),
        "steps": int(e.size),
        "failed": int(failed),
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


def build_model(config: TrainConfig, env: Any) -> Any:
    """The SB3 model of ``config`` on the vectorized ``env``."""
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
            seed=config.seed,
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
        seed=config.seed,
        device="cpu",
        verbose=0,
    )


def _callbacks(config: TrainConfig, out: Path, eval_env: Any) -> list[Any]:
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
                desc=f"train {config.algo}/{config.obs}",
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


def train(config: TrainConfig) -> dict[str, Any]:
    """Train, save, score; return the timing and the score rows (also written to ``config.out``)."""
    import numpy as np
    import torch
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from benchmarks.runinfo import write_config, write_csv
    from controllers.rl import RLPolicy, save_metadata

    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "train_config.json").write_text(json.dumps(dataclasses.asdict(config), indent=2) + "\n")
    write_config(out, dataclasses.asdict(config), train_config=dataclasses.asdict(config))
    torch.set_num_threads(config.torch_threads)

    vec_cls = SubprocVecEnv if config.vec_env == "subproc" else DummyVecEnv
    env = make_vec_env(
        _make_training_env, n_envs=config.n_envs, seed=config.seed, vec_env_cls=vec_cls, env_kwargs={"config": config}
    )
    eval_env = make_vec_env(_make_eval_env, n_envs=1, seed=config.eval_seed, env_kwargs={"config": config})
    model = build_model(config, env)
    dt = float(env.get_attr("dt")[0])
    command = " ".join(["flexarm", *sys.argv[1:]]) if sys.argv and "train-rl" in sys.argv else None
    meta = {
        "algo": config.algo,
        "obs": config.obs,
        "estimator": config.estimator_name,
        "dt": dt,
        "offset_limit": config.offset_limit,
        "frame_skip": config.frame_skip,
        "scenario": config.scenario,
        "seed": config.seed,
        "steps": config.steps,
        "command": command,
        "train_config": dataclasses.asdict(config),
    }

    start = time.perf_counter()
    model.learn(total_timesteps=config.steps, callback=_callbacks(config, out, eval_env))
    wall = time.perf_counter() - start
    env.close()
    eval_env.close()
    model.save(out / "final_model.zip")
    save_metadata(out / "final_model.zip", **meta, model="final")
    if not (out / "best_model.zip").exists():  # no evaluation happened: the final model is the best known
        model.save(out / "best_model.zip")
    save_metadata(out / "best_model.zip", **meta, model="best periodic evaluation")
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
        "best_model": RLPolicy(out / "best_model.zip", offset_limit=config.offset_limit),
        "final_model": RLPolicy(out / "final_model.zip", offset_limit=config.offset_limit),
    }
    for name, predictor in predictors.items():
        for k in range(config.score_episodes):
            rows.append(
                {
                    "policy": name,
                    "seed": config.score_seed + k,
                    **score_episode(predictor, config, config.score_seed + k),
                }
            )
    write_csv(out / "score.csv", rows)
    summary = {}
    for name in predictors:
        sel = [r for r in rows if r["policy"] == name]
        summary[name] = {
            key: float(np.mean([r[key] for r in sel]))
            for key in ("tip_error_mean", "tip_error_rms", "reward", "peak_torque", "failed")
        }
    (out / "score_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return {"timing": timing, "summary": summary}


# ---------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexarm train-rl`` (the main fields of :class:`TrainConfig`)."""
    d = TrainConfig.__dataclass_fields__
    parser.add_argument("--algo", default=d["algo"].default, help="ppo or sac (default %(default)s)")
    parser.add_argument("--steps", type=int, default=d["steps"].default, help="training steps (default %(default)s)")
    parser.add_argument("--seed", type=int, default=d["seed"].default, help="seed (default %(default)s)")
    parser.add_argument("--obs", default=d["obs"].default, help="hidden, estimated or oracle (default %(default)s)")
    parser.add_argument(
        "--estimator", default=d["estimator"].default, help="estimator for --obs estimated (default %(default)s)"
    )
    parser.add_argument("--out", type=Path, default=Path(d["out"].default), help="output directory")
    parser.add_argument("--n-envs", type=int, default=d["n_envs"].default, help="vectorized envs (default %(default)s)")
    parser.add_argument("--vec-env", default=d["vec_env"].default, help="dummy or subproc (default %(default)s)")
    parser.add_argument(
        "--offset-limit",
        type=float,
        default=d["offset_limit"].default,
        help="servo offset at |a| = 1, rad (default %(default)s)",
    )
    parser.add_argument(
        "--frame-skip",
        type=int,
        default=d["frame_skip"].default,
        help="1 ms samples per control step (default %(default)s: 100 Hz)",
    )
    parser.add_argument(
        "--eval-freq",
        type=int,
        default=d["eval_freq"].default,
        help="evaluate every this many steps (default %(default)s)",
    )
    parser.add_argument(
        "--score-episodes",
        type=int,
        default=d["score_episodes"].default,
        help="fixed-seed scoring episodes (default %(default)s)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run ``flexarm train-rl``; a bad value prints a message naming it and returns 2."""
    try:
        config = TrainConfig(
            algo=args.algo,
            steps=args.steps,
            seed=args.seed,
            obs=args.obs,
            estimator=args.estimator,
            out=str(args.out),
            n_envs=args.n_envs,
            vec_env=args.vec_env,
            offset_limit=args.offset_limit,
            frame_skip=args.frame_skip,
            eval_freq=args.eval_freq,
            score_episodes=args.score_episodes,
            progress=not args.no_progress,
        )
    except ValueError as err:
        print(f"flexarm train-rl: error: {err}", file=sys.stderr)
        return 2
    result = train(config)
    t = result["timing"]
    print(
        f"trained {t['steps']} steps in {t['wall_time_s']:.1f} s ({t['steps_per_s']:.0f} steps/s); "
        f"model {t['model_bytes'] / 1024:.0f} kB in {config.out}"
    )
    print("policy        tip error mean (mrad)  rms (mrad)  reward   peak torque (N·m)  failed")
    for name, s in result["summary"].items():
        print(
            f"{name:12s}  {1e3 * s['tip_error_mean']:21.3f}  {1e3 * s['tip_error_rms']:10.3f}  "
            f"{s['reward']:7.1f}  {s['peak_torque']:17.1f}  {s['failed']:.2f}"
        )
    return 0
