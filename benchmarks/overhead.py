"""``flexarm overhead``: what the executor layer costs per case, ``--jobs`` against a Dask LocalCluster.

Every executor runs the same ``--cases`` no-op cases (a case returns a few tidy rows, as a real
one does) through :func:`benchmarks.parallel.run_cases`, journaled like a real sweep. For each it
reports the start-up time (workers started, before the first case) and the overhead per case:
the wall time of the cases over their number, which for a no-op is all overhead (pickling, the
round trip to the worker, the journal's write). Writes ``overhead.csv`` and ``config.json``.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmarks.argtypes import out_dir, positive_int
from benchmarks.dataclass_args import option
from benchmarks.parallel import DEFAULT_JOBS, ExecutorSpec, _require_distributed, open_workers, run_cases
from benchmarks.runinfo import staged_output, write_config, write_csv


def noop(case: int) -> list[dict[str, Any]]:
    """A case that does nothing but return rows shaped like Table 2's (three thresholds)."""
    return [{"seed": case, "threshold": t, "converged": True, "time_s": 0.1 * t} for t in (0.1, 0.05, 0.02)]


@dataclass(frozen=True)
class Config:
    """``flexarm overhead``: how many no-op cases, on how many workers.

    Parameters
    ----------
    cases : int
        No-op cases per executor.
    jobs : int
        Local worker processes (and Dask LocalCluster workers).
    no_dask : bool
        Local processes only.
    out : Path
        Output folder.
    """

    cases: int = option(2000, parse=positive_int)
    jobs: int = option(DEFAULT_JOBS, parse=positive_int)
    no_dask: bool = False
    out: Path = option(Path("runs/overhead"), parse=out_dir, recorded=False)


def measure(spec: Any, cases: int) -> dict[str, float]:
    """Start-up time and overhead per case (s) of one executor spec."""
    with tempfile.TemporaryDirectory() as journal:
        started = time.perf_counter()
        with open_workers(spec, cases, log=lambda message: None) as workers:
            ready = time.perf_counter()
            run_cases(noop, range(cases), workers, out=Path(journal), progress=False)
            done = time.perf_counter()
    return {"startup_s": ready - started, "per_case_s": (done - ready) / cases}


def run(args: Config) -> int:
    """Measure every executor, write overhead.csv and config.json."""
    specs = [ExecutorSpec(jobs=1), ExecutorSpec(jobs=args.jobs)]
    if not args.no_dask:
        _require_distributed()
        specs.append(ExecutorSpec(jobs=args.jobs, scheduler="local"))
    with staged_output(args.out) as stage:
        rows = []
        for spec in specs:
            figures = measure(spec, args.cases)
            rows.append({"executor": spec.describe(), "cases": args.cases, **figures})
            print(
                f"{spec.describe():45s} start-up {figures['startup_s']:6.2f} s, "
                f"overhead per case {1e3 * figures['per_case_s']:7.3f} ms"
            )
        write_csv(stage / "overhead.csv", rows)
        write_config(stage, args, results=rows)
    print(f"wrote {args.out}/overhead.csv, config.json")
    return 0
