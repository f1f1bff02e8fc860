"""``flexarm perf``: simulation and estimator speed, side by side with Gymnasium's references, in one run.

Measures, in one process:

- steps/s of ``FlexArm-v0`` and of Gymnasium's ``Pendulum-v1``, both built by ``gym.make`` (single
  env, FlexArm with its default noise on and 1 ms step), and their ratio;
- env-steps/s of the FlexArm vector env and of Gymnasium's native ``CartPole-v1`` vector env
  (both ``gym.make_vec(..., vectorization_mode="vector_entry_point")``) at each ``--sizes`` N, for
  the FlexArm vector env's two backends: ``numpy`` (the reference) and ``compiled`` (the optional C
  kernel, skipped with the reason when it is not built);
- µs per ``update`` of each estimator of ``estimators.available()`` over a recorded ``exp1``
  episode, and samples/s of the offline (vectorized) path of those that have one.

Each figure is the best of ``--repeats`` timed runs of about ``--seconds`` each
(``time.perf_counter``). Writes ``perf.csv`` (tidy, one measurement a row) and ``config.json`` to
``--out``; with ``--json`` the results go to stdout as JSON and the table to stderr.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

COLUMNS = ["section", "subject", "num_envs", "metric", "value", "unit", "reference", "ratio"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=1.0, help="time per timed run (s, default 1.0)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per figure; the best counts (default 3)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 1024], help="vector env sizes N (default 64 1024)")
    parser.add_argument("--out", type=Path, default=Path("runs/perf"), help="output folder (default runs/perf)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON on stdout")


def _check_args(args: argparse.Namespace) -> None:
    if not args.seconds > 0:
        raise ValueError(f"--seconds must be > 0, got {args.seconds!r}")
    if args.repeats < 1:
        raise ValueError(f"--repeats must be >= 1, got {args.repeats!r}")
    bad = [n for n in args.sizes if n < 1]
    if bad:
        raise ValueError(f"--sizes must be >= 1, got {bad!r}")


def best_rate(run_n: Callable[[int], None], seconds: float, repeats: int) -> float:
    """Best-of-``repeats`` rate (calls/s) of ``run_n(n)``, which performs ``n`` calls.

    ``n`` is calibrated so that one timed run lasts about ``seconds``.
    """
    from time import perf_counter

    n = 1
    while True:  # calibrate: double until a run takes >= 5 % of the budget
        t0 = perf_counter()
        run_n(n)
        elapsed = perf_counter() - t0
        if elapsed >= 0.05 * seconds or n >= 1 << 24:
            break
        n *= 2
    n = max(1, int(n * seconds / max(elapsed, 1e-9)))
    best = float("inf")
    for _ in range(repeats):
        t0 = perf_counter()
        run_n(n)
        best = min(best, perf_counter() - t0)
    return n / best


def _single_env_runner(env: Any) -> Callable[[int], None]:
    import numpy as np

    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)

    def run_n(n: int) -> None:
        step, reset = env.step, env.reset
        for _ in range(n):
            _, _, terminated, truncated, _ = step(action)
            if terminated or truncated:
                reset()

    return run_n


def _vector_env_runner(env: Any) -> Callable[[int], None]:
    import numpy as np

    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)

    def run_n(n: int) -> None:
        step = env.step
        for _ in range(n):
            step(action)

    return run_n


def measure_envs(seconds: float, repeats: int, sizes: list[int]) -> tuple[list[dict[str, Any]], str | None]:
    """Rows for the single-env and vector-env sections, and why the compiled backend was skipped (or None)."""
    import gymnasium as gym

    import flexarm_env  # noqa: F401  (registers FlexArm-v0)
    from flexarm_env import compiled

    skipped = None if compiled.available() else f"compiled backend skipped: {compiled.unavailable_reason()}"
    backends = ["numpy"] + (["compiled"] if skipped is None else [])

    rows: list[dict[str, Any]] = []
    rates = {}
    for env_id in ("FlexArm-v0", "Pendulum-v1"):
        env = gym.make(env_id)
        rates[env_id] = best_rate(_single_env_runner(env), seconds, repeats)
        env.close()
    rows.append(
        _row(
            "single",
            "FlexArm-v0",
            1,
            "steps_per_s",
            rates["FlexArm-v0"],
            "1/s",
            "Pendulum-v1",
            rates["FlexArm-v0"] / rates["Pendulum-v1"],
        )
    )
    rows.append(_row("single", "Pendulum-v1", 1, "steps_per_s", rates["Pendulum-v1"], "1/s"))
    for n in sizes:
        vec_rates = {}
        for subject in ("CartPole-v1", *(f"FlexArm-v0 {backend}" for backend in backends)):
            env_id, _, backend = subject.partition(" ")
            kwargs = {"backend": backend} if backend else {}
            env = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
            vec_rates[subject] = n * best_rate(_vector_env_runner(env), seconds, repeats)
            env.close()
        for backend in backends:
            subject = f"FlexArm-v0 {backend}"
            rows.append(
                _row(
                    "vector",
                    subject,
                    n,
                    "env_steps_per_s",
                    vec_rates[subject],
                    "1/s",
                    "CartPole-v1",
                    vec_rates[subject] / vec_rates["CartPole-v1"],
                )
            )
        rows.append(_row("vector", "CartPole-v1", n, "env_steps_per_s", vec_rates["CartPole-v1"], "1/s"))
    return rows, skipped


def measure_estimators(seconds: float, repeats: int) -> tuple[list[dict[str, Any]], str | None]:
    """Rows for the estimator section, or no rows and the reason when ``estimators`` is missing."""
    try:
        import estimators
    except ImportError as err:
        return [], f"estimators not importable ({err}); estimator section skipped"
    from flexarm_env import record

    # A 60 s rig-like recording (issue 3 measures the offline speed-up on 60 s): exp2, 15 periods.
    rec = record("exp2", payload="m2", seed=0, scenario_kwargs={"periods": 15})
    t, theta_m, torque = rec.t, rec.theta_m, rec.torque
    samples = list(zip(t.tolist(), theta_m.tolist(), torque.tolist()))
    rows: list[dict[str, Any]] = []
    for name in estimators.available():
        est = estimators.make(name)

        def online(n: int, est: Any = est) -> None:
            done = 0
            while done < n:  # replay the episode from the constructed state as often as needed
                est.restart()
                update = est.update
                for a, b, c in samples[: n - done]:
                    update(a, b, c)
                done += min(n - done, len(samples))

        online_rate = best_rate(online, seconds, repeats)
        rows.append(_row("estimator", name, "", "us_per_update", 1e6 / online_rate, "us"))
        if getattr(est, "batch", None) is not None:

            def offline(n: int, est: Any = est) -> None:
                for _ in range(n):
                    estimators.run(est, t, theta_m, torque)

            rate = best_rate(offline, seconds, repeats) * len(t)
            rows.append(
                _row("estimator_offline", name, "", "samples_per_s", rate, "1/s", "online update", rate / online_rate)
            )
    return rows, None


def _row(
    section: str,
    subject: str,
    num_envs: int | str,
    metric: str,
    value: float,
    unit: str,
    reference: str = "",
    ratio: float | str = "",
) -> dict[str, Any]:
    return {
        "section": section,
        "subject": subject,
        "num_envs": num_envs,
        "metric": metric,
        "value": value,
        "unit": unit,
        "reference": reference,
        "ratio": ratio,
    }


def format_table(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table (values to 3 significant figures, ratios to 2 decimals)."""
    lines = ["| section | subject | N | metric | value | vs | ratio |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        ratio = f"{r['ratio']:.2f}" if isinstance(r["ratio"], float) else ""
        lines.append(
            f"| {r['section']} | {r['subject']} | {r['num_envs']} | {r['metric']} | {r['value']:.3g} | "
            f"{r['reference']} | {ratio} |"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import json

    from benchmarks.runinfo import write_config, write_csv

    _check_args(args)
    rows, skipped_env = measure_envs(args.seconds, args.repeats, list(args.sizes))
    est_rows, skipped_est = measure_estimators(args.seconds, args.repeats)
    rows += est_rows
    skipped = "; ".join(reason for reason in (skipped_env, skipped_est) if reason) or None
    out: Path = args.out
    write_csv(out / "perf.csv", rows, COLUMNS)
    ratios = {}
    for r in rows:
        if r["reference"]:
            size = f" (N={r['num_envs']})" if r["section"] == "vector" else ""
            ratios[f"{r['subject']} vs {r['reference']}{size}"] = r["ratio"]
    write_config(out, args, ratios=ratios, skipped=skipped)
    text = format_table(rows) + "\n\nratios: " + ", ".join(f"{k}: {v:.2f}" for k, v in ratios.items())
    if skipped:
        text += f"\n{skipped}"
    text += f"\nwrote {out / 'perf.csv'} and {out / 'config.json'}"
    if args.json:
        print(text, file=sys.stderr)
        print(json.dumps({"rows": rows, "ratios": ratios, "skipped": skipped}, indent=2))
    else:
        print(text)
    return 0
