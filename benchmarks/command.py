"""The tail every case-running command shares: run the cases, write the files, print the report.

A command is its ``Config`` (a frozen dataclass that is its command line, through
:mod:`benchmarks.dataclass_args`), the cases it builds from it, :func:`run_command` (the cases
run through :func:`benchmarks.parallel.run_cases` while the files go to the staged folder of
:func:`benchmarks.runinfo.staged_output`) and a report: a function of the staged folder and the
results that writes the files and returns the text printed once they are in place.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from benchmarks.dataclass_args import command_line
from benchmarks.parallel import ExecutorOptions, executor_from_args, open_workers, run_cases
from benchmarks.runinfo import staged_output, write_config

C = TypeVar("C")
R = TypeVar("R")


def run_command(
    config: ExecutorOptions,
    out: Path,
    run_case: Callable[[C], R],
    cases: Iterable[C],
    total: int,
    report: Callable[[Path, Sequence[R]], str],
    *,
    desc: str,
    unit: str = "case",
    check: Callable[[Any], Any] | None = None,
) -> int:
    """Run ``cases`` where ``config`` says, then ``report(stage, results)``; print its text; return 0.

    Parameters
    ----------
    config : ExecutorOptions
        The command's config: ``--jobs``, ``--scheduler``, ``--resume``, ``--no-progress``.
    out : Path
        The output folder (``--out``); the cases' journal goes there, the files through its staged folder.
    run_case : callable
        The pure function of one case.
    cases : iterable
        The cases, streamed.
    total : int
        How many cases there are (for the progress bar and the number of workers).
    report : callable
        ``report(stage, results)`` writes the files into the staged folder from the results in
        case order and returns the report printed once the files are in place.
    desc, unit : str
        The progress bar's label and unit.
    check : callable, optional
        Refuses a journaled result of an older format (see :func:`benchmarks.parallel.run_cases`).
    """
    spec = executor_from_args(config)
    with open_workers(spec, total) as workers, staged_output(out) as stage:
        results = run_cases(
            run_case,
            cases,
            workers,
            total=total,
            out=out,
            resume=config.resume,
            progress=not config.no_progress,
            desc=desc,
            unit=unit,
            check=check,
        )
        text = report(stage, results)
    print(text)  # once the files are in place
    return 0


def write_report(
    out: Path,
    name: str,
    config: ExecutorOptions,
    text: str,
    started: float,
    argv: Sequence[str] | None = None,
    **extra: Any,
) -> str:
    """The report ``text`` with its "Made by" line, written to ``out/NAME.md``, and ``out/config.json``.

    Parameters
    ----------
    out : Path
        The staged output folder.
    name : str
        The command (``table2``): the report is ``NAME.md``.
    config : ExecutorOptions
        The command's config, recorded in config.json and written back as its command line.
    text : str
        The report, Markdown.
    started : float
        ``time.perf_counter()`` when the command started (s).
    argv : sequence of str, optional
        The command line to show; by default :func:`benchmarks.dataclass_args.command_line`'s.
    **extra
        More entries of config.json (the figures, the tiers, ...).

    Returns
    -------
    str
        The report with its "Made by" line.
    """
    elapsed = time.perf_counter() - started
    line = " ".join(command_line(name, config) if argv is None else argv)
    text += f"\n\nMade by `flexarm {line}` in {elapsed:.0f} s.\n"
    (out / f"{name}.md").write_text(text)
    write_config(out, config, elapsed_s=round(elapsed, 1), executor=executor_from_args(config).describe(), **extra)
    return text
