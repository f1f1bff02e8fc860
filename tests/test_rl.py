"""The RL baseline: observation wrappers, the saved-policy predictor, a smoke training run, the shipped model."""

import dataclasses
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flexarm_env  # noqa: F401
from benchmarks import dataclass_args, train_rl
from benchmarks.stats import mean_t_ci
from benchmarks.train_rl import TrainConfig, ZeroAction, score_episode
from controllers.rl import (
    SHIPPED_MODEL,
    PolicyObservation,
    RLPolicy,
    feature_size,
    payload_feature,
    wrap_env,
)

pytest.importorskip("stable_baselines3")


def _estimator_names():
    try:
        import estimators

        return list(estimators.available())
    except (ImportError, AttributeError):
        return []


HAVE_ALGEBRAIC = "algebraic" in _estimator_names()
#: An env observation of zeros with a fresh torque reading (``torque_fresh`` = 1).
FRESH_ZEROS = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
VARIANTS = ["hidden", "oracle"] + (["estimated"] if HAVE_ALGEBRAIC else [])


def _env(**kwargs):
    base = {"scenario": "pick_and_place", "frame_skip": 10, "offset_limit": 0.02}
    return gym.make("FlexArm-v1", **{**base, **kwargs})


@pytest.mark.parametrize("obs", VARIANTS)
def test_wrapped_observation_spaces_pass_check_env(obs):
    env = wrap_env(_env(), obs, "algebraic" if obs == "estimated" else None)
    assert env.observation_space.shape == (feature_size(obs),)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "wrapped env" notice of check_env
        check_env(env, skip_render_check=True)
    o, _ = env.reset(seed=0)
    for _ in range(50):
        assert env.observation_space.contains(o)
        o, *_ = env.step(np.array([0.3], dtype=np.float32))


@dataclass(frozen=True)
class _Est:
    mass: float
    valid: bool


class SpyEstimator:
    """Returns a known sequence and records what it was fed."""

    def __init__(self):
        self.inputs, self.outputs, self.resets = [], [], []

    def reset(self, t0=None):
        self.resets.append(t0)

    def update(self, t, theta_m, torque):
        k = len(self.inputs)
        self.inputs.append((t, theta_m, torque))
        out = _Est(math.nan if k < 3 else 1.0 + 0.01 * k, k % 4 != 1)
        self.outputs.append(out)
        return out


class RawObs(gym.ObservationWrapper):
    """Keeps the raw FlexArm-v1 observations the policy wrapper receives."""

    def __init__(self, env):
        super().__init__(env)
        self.seen = []

    def observation(self, observation):
        self.seen.append(np.array(observation, dtype=float))
        return observation


def test_estimated_wrapper_appends_exactly_what_the_estimator_returns():
    spy = SpyEstimator()
    raw = RawObs(_env())
    env = wrap_env(raw, "estimated", spy)
    obs, _ = env.reset(seed=3)
    got = [obs]
    for _ in range(400):  # past the first grasp (0.75 s)
        obs, *_ = env.step(np.zeros(1))
        got.append(obs)
    dt = env.unwrapped.dt
    for k, (o, r, (t, th, gam), e) in enumerate(zip(got, raw.seen, spy.inputs, spy.outputs)):
        assert t == pytest.approx(k * dt)
        assert (th, gam) == (r[0], r[2])  # θm and Γ of the env's observation
        assert o[7] == np.float32(payload_feature(e.mass))
        assert o[8] == (1.0 if e.valid else 0.0)
    assert payload_feature(math.nan) == 0.0
    # reset at the episode start and at every gripper change, at the builder's clock
    grip = np.array([r[5] for r in raw.seen])
    changes = np.flatnonzero(np.diff(grip) != 0) + 1
    assert changes.size >= 1
    assert spy.resets == [0.0] + [pytest.approx(k * dt) for k in changes]


@pytest.mark.skipif(not HAVE_ALGEBRAIC, reason="needs the algebraic estimator")
def test_estimated_wrapper_matches_the_algebraic_estimator_run_by_hand():
    import estimators

    raw = RawObs(_env())
    env = wrap_env(raw, "estimated", "algebraic")
    obs, _ = env.reset(seed=5)
    got = [obs]
    for _ in range(300):
        obs, _, _, _, info = env.step(np.zeros(1))
        got.append(obs)
    est = estimators.make("algebraic")
    est.reset(t0=0.0)
    dt = env.unwrapped.dt
    gripper = raw.seen[0][5]
    for k, (o, r) in enumerate(zip(got, raw.seen)):
        if r[5] != gripper:
            est.reset(t0=k * dt)
        gripper = r[5]
        e = est.update(k * dt, r[0], r[2])
        assert o[7] == np.float32(payload_feature(e.mass)) and o[8] == float(e.valid)
    assert got[-1][8] == 1.0 and abs(got[-1][7] + 2.0 - info["payload"]) < 0.05  # identified


def test_oracle_wrapper_appends_the_true_payload():
    env = wrap_env(_env(), "oracle")
    obs, info = env.reset(seed=1)
    for _ in range(200):
        assert obs[7] == np.float32(payload_feature(info["payload"])) and obs[8] == 1.0
        obs, _, _, _, info = env.step(np.zeros(1))


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="'visible'"):
        PolicyObservation("visible", 0.01)
    with pytest.raises(ValueError, match="estimator"):
        PolicyObservation("estimated", 0.01)
    with pytest.raises(ValueError, match="estimator"):
        PolicyObservation("hidden", 0.01, SpyEstimator())
    with pytest.raises(ValueError, match="dt"):
        PolicyObservation("hidden", -1.0)
    with pytest.raises(ValueError, match="payload"):
        PolicyObservation("oracle", 0.01)(FRESH_ZEROS)
    with pytest.raises(ValueError, match="shape"):
        PolicyObservation("hidden", 0.01)(np.zeros(5))
    with pytest.raises(ValueError, match="'dqn'"):
        TrainConfig(algo="dqn")
    with pytest.raises(ValueError, match="steps"):
        TrainConfig(steps=0)
    with pytest.raises(ValueError, match="'nope'"):
        TrainConfig(obs="estimated", estimator="nope")
    with pytest.raises(ValueError, match="no saved model"):
        RLPolicy("does/not/exist.zip")
    with pytest.raises(ValueError, match="'bogus'"):
        TrainConfig(preset="rig,bogus")
    with pytest.raises(ValueError, match="native"):
        TrainConfig(preset="rig,hard", vec_env="dummy")
    with pytest.raises(ValueError, match="multiple of the 2 tiers"):
        TrainConfig(preset="rig,hard", n_envs=5)
    assert TrainConfig(preset=" rig, hard").presets == ("rig", "hard")


def _status(argv: list[str]) -> int:
    """``flexarm ARGV``'s exit status, argparse's usage errors included."""
    from benchmarks.cli import main

    try:
        return main(argv)
    except SystemExit as stop:
        return int(stop.code)


def test_cli_names_a_bad_value(capsys):
    assert _status(["train-rl", "--algo", "dqn", "--steps", "10"]) == 2
    assert "'dqn'" in capsys.readouterr().err


@pytest.mark.parametrize("vec_env", ["native", "dummy"])
def test_smoke_training_saves_loads_and_acts(tmp_path, vec_env):
    from stable_baselines3.common.evaluation import evaluate_policy

    config = TrainConfig(
        steps=2048,
        first_seed=1,
        obs="oracle",
        scenario="pick_and_place",
        offset_limit=0.02,
        out=tmp_path,
        n_envs=4,
        vec_env=vec_env,
        ppo_n_steps=128,
        ppo_batch_size=128,
        ppo_n_epochs=2,
        eval_freq=1024,
        eval_episodes=1,
        score_episodes=1,
        progress=False,
    )
    result = train_rl.train(config)
    for name in (
        "best_model.zip",
        "best_model.json",
        "final_model.zip",
        "train_config.json",
        "config.json",
        "timing.json",
        "score.csv",
        "evaluations.csv",
    ):
        assert (tmp_path / name).is_file(), name
    settings = json.loads((tmp_path / "train_config.json").read_text())
    assert (settings["steps"], settings["seeds"], settings["first_seed"], settings["seed"]) == (2048, 1, 1, 1)
    assert train_rl.config_from_record(settings) == config  # the record gives the run's config back
    assert result["timing"]["steps"] >= 2048 and result["timing"]["steps_per_s"] > 0
    meta = json.loads((tmp_path / "best_model.json").read_text())
    assert (meta["obs"], meta["seed"], meta["dt"]) == ("oracle", 1, 0.01)

    policy = RLPolicy(tmp_path / "best_model.zip", dt=0.01, offset_limit=0.02)
    env = _env()
    obs, info = env.reset(seed=0)
    policy.observe_info(info)
    action, state = policy.predict(obs, episode_start=np.array([True]))
    assert action.shape == (1,) and action.dtype == np.float32 and -1 <= action[0] <= 1 and state is None
    batched, _ = policy.predict(obs[None, :])
    assert batched.shape == (1, 1)

    from controllers import OracleInfo

    short = OracleInfo(gym.wrappers.TimeLimit(_env(), 100), policy)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # evaluate_policy's "no Monitor wrapper" notice
        mean, std = evaluate_policy(policy, short, n_eval_episodes=1, deterministic=True)
    assert np.isfinite(mean) and mean < 0


def test_predictor_builds_the_same_observation_as_the_training_wrapper(tmp_path):
    """One builder: the features the model sees at scoring equal those the training env made."""
    config = TrainConfig(
        steps=64,
        obs="hidden",
        scenario="pick_and_place",
        offset_limit=0.02,
        out=tmp_path,
        n_envs=2,
        ppo_n_steps=32,
        ppo_batch_size=32,
        ppo_n_epochs=1,
        eval_freq=10_000,
        score_episodes=1,
        progress=False,
    )
    train_rl.train(config)
    policy = RLPolicy(tmp_path / "final_model.zip", offset_limit=0.02)
    seen = []
    inner = policy.model.predict
    policy.model.predict = lambda x, **kw: (seen.append(np.array(x)), inner(x, **kw))[1]
    raw = RawObs(_env())
    env = wrap_env(raw, "hidden")
    obs, _ = env.reset(seed=2)
    wrapped = [obs]
    for k in range(100):
        policy.predict(raw.seen[-1], episode_start=np.array([k == 0]))
        obs, *_ = env.step(np.array([0.1 * np.sin(k)]))
        wrapped.append(obs)
    np.testing.assert_array_equal(np.array(seen), np.array(wrapped[:100]))


def test_a_faster_caller_gets_the_action_held_like_frame_skip():
    """At 1 kHz with offset_limit 0.1 (the vibration benchmark's env) the policy gives the same run."""
    if not SHIPPED_MODEL.is_file():
        pytest.skip("no shipped model")
    with pytest.raises(ValueError, match="dt=0.003"):
        RLPolicy(dt=0.003)
    meta = json.loads(SHIPPED_MODEL.with_suffix(".json").read_text())
    runs = []
    for frame_skip, offset_limit in ((meta["frame_skip"], meta["offset_limit"]), (1, 0.1)):
        env = gym.make("FlexArm-v1", scenario="pick_and_place", frame_skip=frame_skip, offset_limit=offset_limit)
        policy = RLPolicy(dt=env.unwrapped.dt, offset_limit=offset_limit)
        obs, info = env.reset(seed=7)
        tip = []
        for k in range(300 // frame_skip):
            policy.observe_info(info)
            action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
            obs, _, _, _, info = env.step(action)
            tip.append(info["theta_t"])
        runs.append(np.array(tip))
    np.testing.assert_allclose(runs[0], runs[1][meta["frame_skip"] - 1 :: meta["frame_skip"]], rtol=0, atol=1e-6)


def test_shipped_model_is_small_and_beats_open_loop():
    assert SHIPPED_MODEL.is_file(), "benchmarks/data/ppo_flexarm.zip is missing"
    assert SHIPPED_MODEL.stat().st_size < 1_000_000
    meta = json.loads(SHIPPED_MODEL.with_suffix(".json").read_text())
    for key in ("command", "seed", "steps", "obs", "algo"):
        assert meta[key] is not None, key
    keys = ("preset", "scenario", "frame_skip", "offset_limit")
    config = TrainConfig(**{k: meta[k] for k in keys})
    policy = RLPolicy(offset_limit=config.offset_limit)
    seed = 4242  # not a training, evaluation or scoring seed of the run
    rl = score_episode(policy, config, seed)
    open_loop = score_episode(ZeroAction(), config, seed)
    assert not rl["failed"]
    # measured (rig, the first tier of its rig,hard mix; a mix episode): 0.78 mrad against 5.66 mrad
    # (reward -3.7 against -128)
    assert rl["tip_error_mean"] < 0.3 * open_loop["tip_error_mean"], (rl, open_loop)
    assert rl["reward"] > open_loop["reward"], (rl, open_loop)


def test_estimator_clock_across_episodes():
    """Without restart(), the estimator's time keeps increasing across episodes; with it, each starts at 0."""
    spy = SpyEstimator()
    builder = PolicyObservation("estimated", 0.01, spy)
    for _ in range(2):
        builder(FRESH_ZEROS, start=True)
        builder(FRESH_ZEROS)
    assert [t for t, _, _ in spy.inputs] == pytest.approx([0.0, 0.01, 0.02, 0.03])
    assert spy.resets == pytest.approx([0.0, 0.02])
    if HAVE_ALGEBRAIC:
        builder = PolicyObservation("estimated", 0.01, "algebraic")
        first = [builder(np.array([0.1 * k, 0, 20.0, 0, 0, 0, 1]), start=k == 0) for k in range(20)]
        again = [builder(np.array([0.1 * k, 0, 20.0, 0, 0, 0, 1]), start=k == 0) for k in range(20)]
        np.testing.assert_array_equal(first, again)


def test_cli_is_generated_from_every_train_config_field():
    import argparse
    import dataclasses

    parser = argparse.ArgumentParser()
    train_rl.add_arguments(parser)
    helps = dataclass_args.field_help(TrainConfig)
    flags = {a.dest: a for a in parser._actions if a.dest != "help"}
    names = [f.name for f in dataclasses.fields(TrainConfig)]
    assert sorted(flags) == sorted(names)
    assert all(helps[name] for name in names), [n for n in names if not helps.get(n)]
    assert dataclass_args.config_from_args(TrainConfig, parser.parse_args([])) == TrainConfig()
    argv = [
        "--algo=sac",
        "--steps=5000",
        "--seeds",
        "2",
        "--first-seed=3",
        "--obs=estimated",
        "--offset-limit=0.03",
        "--net-arch",
        "32",
        "16",
        "--no-noise",
        "--no-progress",
        "--vec-env=dummy",
        "--learning-rate=1e-3",
        "--out=somewhere",
    ]
    config = dataclass_args.config_from_args(TrainConfig, parser.parse_args(argv))
    assert config == dataclasses.replace(
        TrainConfig(),
        algo="sac",
        steps=5000,
        seeds=2,
        first_seed=3,
        obs="estimated",
        offset_limit=0.03,
        net_arch=(32, 16),
        noise=False,
        progress=False,
        vec_env="dummy",
        learning_rate=1e-3,
        out=Path("somewhere"),
    )
    assert config.seed_values == (3, 4)


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--offset-limit", "-0.1"], "-0.1"),
        (["--preset", "lab"], "'lab'"),
        (["--seeds", "0"], "'0'"),  # a count: at least one seed
        (["--seeds", "x"], "'x'"),
        (["--seeds", "1", "1"], "'1' given twice"),  # the deprecated seed values
        (["--seeds", "0,-1"], "'-1'"),
        (["--first-seed", "-1"], "'-1'"),
        (["--seeds", "0,1", "--first-seed", "2"], "(0, 1)"),  # seed values take no first seed
        (["--vec-env", "ray"], "'ray'"),
        (["--scenario", "exp9"], "'exp9'"),
    ],
)
def test_cli_bad_values_exit_2_with_one_line(argv, named, capsys):
    assert _status(["train-rl", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err, err


def test_a_failed_seed_leaves_no_half_written_folder_and_no_summary(tmp_path, monkeypatch):
    """Through ``staged_output``: the finished seed is complete, the failed one and the summary absent."""
    real = train_rl._evaluations_rows

    def broken(out):
        if "seed_1" in str(out):  # after seed 1's models and timing.json are written
            raise OSError("disk full (injected)")
        return real(out)

    monkeypatch.setattr(train_rl, "_evaluations_rows", broken)
    config = TrainConfig(
        steps=64,
        seeds=2,
        scenario="exp1",
        out=tmp_path,
        n_envs=2,
        ppo_n_steps=32,
        ppo_batch_size=32,
        ppo_n_epochs=1,
        eval_freq=10_000,
        score_episodes=1,
        progress=False,
    )
    with pytest.raises(OSError, match="injected"):
        train_rl.train(config)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seed_0", "seed_1"]  # no summary, no temporary folder
    assert (tmp_path / "seed_0" / "score.csv").is_file() and (tmp_path / "seed_0" / "config.json").is_file()
    assert list((tmp_path / "seed_1").iterdir()) == []


def test_mean_and_confidence_interval_over_seeds():
    ci = mean_t_ci([1.0, 2.0, 3.0])
    half = 4.302652729911275 * 1.0 / math.sqrt(3)  # t(0.975, 2) · s / √n with s = 1
    assert (ci.value, ci.low, ci.high) == (2.0, pytest.approx(2.0 - half), pytest.approx(2.0 + half))
    assert math.isnan(mean_t_ci([5.0]).low)


def test_several_seeds_write_one_run_each_and_a_summary(tmp_path):
    config = TrainConfig(
        steps=64,
        seeds=2,
        scenario="exp1",
        out=tmp_path,
        n_envs=2,
        ppo_n_steps=32,
        ppo_batch_size=32,
        ppo_n_epochs=1,
        eval_freq=10_000,
        score_episodes=1,
        progress=False,
    )
    result = train_rl.train(config)
    assert [r["seed"] for r in result["runs"]] == [0, 1]
    for seed in (0, 1):
        assert (tmp_path / f"seed_{seed}" / "best_model.zip").is_file()
        assert json.loads((tmp_path / f"seed_{seed}" / "best_model.json").read_text())["seed"] == seed
    summary = json.loads((tmp_path / "seeds_summary.json").read_text())
    per_seed = [r["summary"]["best_model"]["reward"] for r in result["runs"]]
    entry = summary["policies"]["best_model"]["reward"]
    assert entry["mean"] == pytest.approx(np.mean(per_seed))
    assert entry["ci95"][0] <= entry["mean"] <= entry["ci95"][1]
    # open loop is the same two episodes for both seeds: a zero-width interval
    ol = summary["policies"]["open_loop"]["reward"]
    assert ol["ci95"][0] == pytest.approx(ol["mean"]) == pytest.approx(ol["ci95"][1])


def test_the_old_seed_values_warn_and_train_the_same_seeds(tmp_path):
    """``TrainConfig(seeds=(1, 2))``, the old form, trains seeds 1 and 2 exactly as ``seeds=2, first_seed=1``."""
    small = dict(steps=64, scenario="exp1", n_envs=2, ppo_n_steps=32, ppo_batch_size=32, ppo_n_epochs=1)
    small.update(eval_freq=10_000, score_episodes=1, progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new form says nothing
        new = TrainConfig(seeds=2, first_seed=1, out=tmp_path / "count", **small)
    with pytest.deprecated_call(match=r"seed values 1, 2 are deprecated: .* \(here --seeds 2 --first-seed 1\)"):
        old = TrainConfig(seeds=(1, 2), out=tmp_path / "values", **small)
    assert old.seeds == (1, 2) and old.seed_values == new.seed_values == (1, 2)
    assert list(train_rl.run_dirs(old)) == list(train_rl.run_dirs(new)) == [1, 2]
    train_rl.train(new)
    train_rl.train(old)
    for name in ("seeds.csv", "seed_1/score.csv", "seed_2/score.csv", "seed_2/evaluations.csv"):
        assert (tmp_path / "values" / name).read_bytes() == (tmp_path / "count" / name).read_bytes(), name
    with pytest.deprecated_call(match=r"seed values 3, 5 .* one run of --seeds 1 --first-seed S per seed"):
        assert TrainConfig(seeds=(3, 5)).seed_values == (3, 5)  # not a run of seeds: still trained as given
    with pytest.raises(ValueError, match="first_seed goes with a count"):
        TrainConfig(seeds=(0, 1), first_seed=2)
    with pytest.raises(ValueError, match="10000"):
        TrainConfig(seeds=10_001)


@pytest.mark.parametrize(
    ("argv", "seeds", "old"),
    [
        (["--seeds", "3"], (0, 1, 2), False),  # one number is the count
        (["--seeds", "2", "--first-seed", "5"], (5, 6), False),
        ([], (0,), False),
        (["--seeds", "0", "1", "2"], (0, 1, 2), True),  # the old forms: the seed values
        (["--seeds", "4,7"], (4, 7), True),
    ],
)
def test_the_seeds_option_is_a_count_and_the_old_values_still_work(argv, seeds, old, monkeypatch, capsys):
    seen = []
    monkeypatch.setattr(train_rl, "run", lambda config: seen.append(config) or 0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert _status(["train-rl", *argv]) == 0
    (config,) = seen
    assert config.seed_values == seeds
    deprecated = [w for w in caught if issubclass(w.category, DeprecationWarning)]
    err = capsys.readouterr().err
    assert bool(deprecated) == old and ("flexarm train-rl: warning: seeds given as the seed values" in err) == old, err


def test_the_shipped_models_old_record_still_loads():
    """Its metadata holds train_config.seeds as the old list of seed values; it loads, and gives its run back."""
    meta = json.loads(SHIPPED_MODEL.with_suffix(".json").read_text())
    assert meta["train_config"]["seeds"] == [0, 1, 2] and "first_seed" not in meta["train_config"]
    policy = RLPolicy()
    assert policy.metadata["train_config"]["seeds"] == [0, 1, 2] and policy.obs == meta["obs"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a stored record is read as it is, without a warning
        config = train_rl.config_from_record(meta["train_config"])
    assert (config.seeds, config.first_seed, config.seed_values) == (3, 0, (0, 1, 2))
    assert (config.preset, config.steps, config.obs) == ("rig,hard", 300_000, "estimated")
    assert config.out == Path("runs/rl_mix")
    # the command line that trained it, in the old --seeds 0 1 2 form, parses to the same run
    import argparse

    parser = argparse.ArgumentParser()
    train_rl.add_arguments(parser)
    argv = meta["command"].split()
    assert argv[:2] == ["flexarm", "train-rl"] and "--seeds 0 1 2" in meta["command"]
    with pytest.deprecated_call(match="seed values 0, 1, 2"):
        parsed = dataclass_args.config_from_args(TrainConfig, parser.parse_args(argv[2:]))
    assert parsed.seed_values == config.seed_values
    assert dataclasses.replace(parsed, seeds=3) == config
    with pytest.raises(ValueError, match="'seeds_per_run'"):
        train_rl.config_from_record({**meta["train_config"], "seeds_per_run": 2})


def test_vibration_scores_from_a_summary(tmp_path):
    import csv

    medians = {"open_loop": 4.0, "oracle": 1.0, "rl:a": 1.6, "rl:b": 2.2, "rl:c": 1.0}
    path = tmp_path / "vibration_summary.csv"
    with path.open("w", newline="") as f, (tmp_path / "vibration.csv").open("w", newline="") as g:
        w = csv.DictWriter(f, ["scenario", "controller", "metric", "median"])
        tidy = csv.DictWriter(g, ["scenario", "controller", "metric", "seed", "move", "value"])
        w.writeheader()
        tidy.writeheader()
        for metric, scale in (("steady_error", 1.0), ("itae", 10.0)):
            for c, m in medians.items():
                w.writerow({"scenario": "exp1 m1", "controller": c, "metric": metric, "median": m * scale})
                tidy.writerow(
                    {"scenario": "exp1 m1", "controller": c, "metric": metric, "seed": 0, "move": 0, "value": m * scale}
                )
    rows = train_rl.vibration_scores(path, ["rl:a", "rl:b", "rl:c"])
    assert [(r["scenario"], r["metric"]) for r in rows] == [("exp1 m1", "steady_error"), ("exp1 m1", "itae")]
    for r in rows:
        assert r["scores"] == pytest.approx([0.8, 0.6, 1.0]) and r["mean"] == pytest.approx(0.8)
        ci = mean_t_ci([0.8, 0.6, 1.0])
        assert (r["ci95_low"], r["ci95_high"]) == pytest.approx((ci.low, ci.high))
        assert r["oracle_2x"] and r["reference"] == "oracle"
    assert "0.80 [" in train_rl.format_scores(rows)
    with pytest.raises(ValueError, match="rl:d"):
        train_rl.vibration_scores(path, ["rl:d"])


def test_a_policy_scores_on_worker_processes(tmp_path):
    # The command loads the policy in its own process to check the rl: path, which starts torch's
    # OpenMP threads; workers forked from it waited for ever on those threads at their first
    # parallel op (a vibration run of make bench's size with rl: hung with no CPU used). Workers
    # start from a fork server now; the run must finish, and score as on --jobs 1.
    import subprocess
    import sys

    args = ["vibration", "--preset", "paper", "--scenarios", "exp1", "--seeds", "2", "--no-progress"]
    args += ["--controllers", f"open_loop,rl:{SHIPPED_MODEL}"]
    for jobs in ("2", "1"):
        cmd = [sys.executable, "-m", "benchmarks.cli", *args, "--jobs", jobs, "--out", str(tmp_path / jobs)]
        subprocess.run(cmd, check=True, timeout=300, stdout=subprocess.DEVNULL, start_new_session=True)
    assert (tmp_path / "2" / "vibration.csv").read_bytes() == (tmp_path / "1" / "vibration.csv").read_bytes()
