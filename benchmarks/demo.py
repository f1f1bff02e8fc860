"""``flexarm demo``: one scenario open loop through the drive, its sensor traces and a CSV."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks.runinfo import write_figure


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="exp1", help="exp1, exp2, exp3 or pick_and_place (default exp1)")
    parser.add_argument("--payload", default="m2", help="payload in kg or a Table 1 name m1/m2/m3 (default m2)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--motor", default="servo", choices=("servo", "ideal"))
    parser.add_argument("--no-noise", action="store_true", help="ideal sensors")
    parser.add_argument("--out", type=Path, default=Path("runs/demo"))


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from benchmarks.runinfo import write_config, write_csv
    from flexarm_env import record

    payload = args.payload if args.payload in ("m1", "m2", "m3") else float(args.payload)
    rec = record(args.scenario, payload=payload, seed=args.seed, motor=args.motor, noise=not args.no_noise)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    names = ("t", "theta_m", "torque", "torque_true", "theta_t", "payload", "theta_ref")
    write_csv(out / "demo.csv", ({n: float(getattr(rec, n)[k]) for n in names} for k in range(len(rec.t))))
    write_config(out, args, scenario=rec.scenario.description)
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
    print(f"{args.scenario}: {len(rec.t)} samples, peak |Γ| {np.max(np.abs(rec.torque)):.2f} N·m; wrote {out}")
    return 0
