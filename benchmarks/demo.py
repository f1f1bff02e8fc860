"""``flexarm demo``: one scenario open loop through the drive, its sensor traces and a CSV."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.argtypes import UsageError, out_dir, seed
from benchmarks.dataclass_args import option
from benchmarks.runinfo import staged_output, write_config, write_csv, write_figure
from flexarm_env import record

TABLE1_PAYLOADS = ("m1", "m2", "m3")


def payload(text: str) -> str | float:
    """``--payload``: a Table 1 name (m1, m2, m3) or a mass in kg, finite and > 0."""
    if text in TABLE1_PAYLOADS:
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a mass in kg or m1/m2/m3, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a mass in kg > 0 or m1/m2/m3, got {text!r}")
    return value


@dataclass(frozen=True)
class Config:
    """``flexarm demo``: one scenario, one payload, one seed.

    Parameters
    ----------
    scenario : str
        exp1, exp2, exp3 or pick_and_place.
    payload : str or float
        Payload: a Table 1 name (m1, m2, m3) or a mass (kg).
    seed : int
        Random seed, >= 0.
    motor : str
        The drive: servo or ideal.
    no_noise : bool
        Ideal sensors.
    out : Path
        Output folder.
    """

    scenario: str = "exp1"
    payload: str | float = option("m2", parse=payload)
    seed: int = option(0, parse=seed)
    motor: str = option("servo", choices=("servo", "ideal"))
    no_noise: bool = False
    out: Path = option(Path("runs/demo"), parse=out_dir, recorded=False)


def run(args: Config) -> int:
    """Record the scenario, write demo.csv, demo.png and config.json, print one line."""
    import matplotlib

    matplotlib.use("Agg")

    try:
        rec = record(args.scenario, payload=args.payload, seed=args.seed, motor=args.motor, noise=not args.no_noise)
    except ValueError as err:  # the arguments are the only inputs: a ValueError names a bad one
        raise UsageError(str(err)) from None
    with staged_output(args.out) as out:
        _write(out, rec, args)
    print(f"{args.scenario}: {len(rec.t)} samples, peak |Γ| {np.max(np.abs(rec.torque)):.2f} N·m; wrote {args.out}")
    return 0


def _write(out: Path, rec: Any, args: Config) -> None:
    """demo.csv, demo.png and config.json of one recording into ``out``."""
    import matplotlib.pyplot as plt

    names = ("t", "theta_m", "torque", "torque_true", "theta_t", "payload", "theta_ref")
    write_csv(out / "demo.csv", ({n: float(getattr(rec, n)[k]) for n in names} for k in range(len(rec.t))))
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axes[0].plot(rec.t, np.degrees(rec.theta_ref), "--", label="reference")
    axes[0].plot(rec.t, np.degrees(rec.theta_m), label="θm (encoder)")
    axes[0].plot(rec.t, np.degrees(rec.theta_t), label="θt (oracle)")
    axes[0].set_ylabel("angle (deg)")
    axes[0].legend()
    axes[1].plot(rec.t, rec.torque, lw=0.6, label="Γ measured")
    axes[1].plot(rec.t, rec.torque_true, lw=0.8, label="Γ true")
    axes[1].set_ylabel("torque (N·m)")
    axes[1].legend()
    axes[2].plot(rec.t, 1e3 * (rec.theta_m - rec.theta_t))
    axes[2].set_ylabel("deflection (mrad)")
    axes[2].set_xlabel("time (s)")
    fig.suptitle(f"{args.scenario}, payload {rec.payload[0]:.3f} kg")
    write_figure(fig, out / "demo.png")
    write_config(out, args, scenario=rec.scenario.description)
