"""One executor layer behind every sweep: local processes or a Dask distributed cluster.

A sweep is a pure function applied to a stream of *cases* (small frozen dataclasses or plain
values: experiment names, payloads, seeds — never env objects); each case's result depends on
the case alone, so the results do not depend on where or in which order the cases run.

Where they run (the options of :class:`ExecutorOptions`, which :func:`executor_from_args`
reads):

- ``--jobs N`` (default): ``N`` local processes (``concurrent.futures.ProcessPoolExecutor``,
  started by a fork server), ``N = 1`` in this process; capped at the number of cases.
- ``--scheduler ADDRESS``: the workers of a running Dask distributed cluster, through
  ``distributed.Client(ADDRESS).get_executor()`` (a ``concurrent.futures.Executor``);
  ``ADDRESS`` is ``tcp://host:8786`` or a scheduler file (``dask scheduler --scheduler-file``).
- ``--scheduler local``: a ``distributed.LocalCluster`` of ``--jobs`` single-threaded worker
  processes, started for the command and closed after it.

Dask is the optional extra ``pip install 'flexarm[dist]'``. The Dask dashboard's address is
printed when the cluster has one.

Resuming (:func:`run_cases` with ``out``): each finished case is appended at once, as one JSON
line keyed by its case, to ``OUT/cases.jsonl`` (a result that is not plain JSON — one holding
arrays — is pickled to ``OUT/cases/<digest>.pickle`` and the line names the file). With
``resume=True`` the cases already in the journal are not run again; without it a new journal
replaces the old one. A case that raises is reported with its key and traceback
(:class:`SweepFailed`) once every other case has finished; it is not journaled, so ``--resume``
runs it again. A journal line that is not of this journal's shape, or a result the command's
``check`` refuses (one of an older format), stops the command with an error naming the file and
the line. Local workers die with the command, however it dies (:mod:`benchmarks.lifeline`).

Example
-------
>>> spec = ExecutorSpec(jobs=2)                                        # doctest: +SKIP
>>> results = run_cases(run_case, cases, spec, out=Path("runs/x"))     # doctest: +SKIP
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import dataclasses
import hashlib
import json
import multiprocessing
import multiprocessing.forkserver
import os
import pickle
import shutil
import sys
import traceback
from collections.abc import Callable, Iterable, Iterator, Sized
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

from tqdm import tqdm

from benchmarks import lifeline
from benchmarks.argtypes import UsageError, positive_int
from benchmarks.dataclass_args import option
from benchmarks.runinfo import git_commit

T = TypeVar("T")
R = TypeVar("R")

JOURNAL = "cases.jsonl"
PICKLES = "cases"
_JOURNAL_FORMAT = "flexarm cases journal 1"
#: Cases in flight per worker: enough to hide the round trip to a worker, few enough to stream.
WINDOW = 2


# ---------------------------------------------------------------------------- where cases run
@dataclass(frozen=True)
class ExecutorSpec:
    """Where the cases of a sweep run.

    Parameters
    ----------
    jobs : int
        Local worker processes (1: in this process); with ``scheduler="local"``, the number of
        LocalCluster workers. Always capped at the number of cases.
    scheduler : str or None
        None for local processes, ``"local"`` for a LocalCluster, or the address or scheduler
        file of a running Dask distributed scheduler.
    """

    jobs: int = 1
    scheduler: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise ValueError(f"jobs must be a whole number >= 1, got {self.jobs!r}")
        if self.scheduler is not None and (not isinstance(self.scheduler, str) or not self.scheduler.strip()):
            raise ValueError(f"scheduler must be 'local', an address or a scheduler file, got {self.scheduler!r}")

    def describe(self) -> str:
        """One line for logs and config.json: ``"2 local processes"``, ``"Dask at tcp://…"``."""
        if self.scheduler is None:
            return "this process" if self.jobs == 1 else f"{self.jobs} local processes"
        if self.scheduler == "local":
            return f"Dask LocalCluster of {self.jobs} worker processes"
        return f"Dask scheduler {self.scheduler}"


#: Local worker processes by default: two, or one on a one-core machine.
DEFAULT_JOBS = min(2, os.cpu_count() or 1)
_WHERE = "where the cases run"


@dataclass(frozen=True)
class ExecutorOptions:
    """The options of every command that runs its cases through :func:`run_cases`.

    Parameters
    ----------
    jobs : int
        Local worker processes, capped at the number of cases.
    scheduler : str, optional
        Run on Dask: ``local`` (a LocalCluster of ``--jobs`` workers), a scheduler address
        (``tcp://host:8786``) or a scheduler file; needs ``pip install 'flexarm[dist]'``.
    resume : bool
        Skip the cases already finished in ``OUT/cases.jsonl`` (run with the same arguments).
    no_progress : bool
        No progress bar.
    """

    jobs: int = option(DEFAULT_JOBS, parse=positive_int, group=_WHERE)
    scheduler: str | None = option(None, metavar="ADDRESS", group=_WHERE)
    resume: bool = option(False, group=_WHERE)
    no_progress: bool = option(False, group=_WHERE, recorded=False)


def executor_from_args(args: ExecutorOptions | argparse.Namespace) -> ExecutorSpec:
    """The :class:`ExecutorSpec` of a command's options (``--jobs``, ``--scheduler``); raises UsageError."""
    scheduler = getattr(args, "scheduler", None)
    if scheduler is not None:
        scheduler = scheduler.strip()
        if not scheduler:
            raise UsageError("--scheduler is empty; give 'local', tcp://host:port or a scheduler file")
        _require_distributed()
    return ExecutorSpec(jobs=getattr(args, "jobs", 1), scheduler=scheduler)


def _require_distributed() -> None:
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise UsageError("--scheduler needs Dask distributed: pip install 'flexarm[dist]'") from None


@dataclass
class Workers:
    """An open executor: ``executor`` is None when the cases run in this process."""

    executor: cf.Executor | None
    size: int
    description: str
    dashboard: str | None = None


@contextlib.contextmanager
def open_workers(spec: ExecutorSpec, n_cases: int, log: Callable[[str], None] | None = None) -> Iterator[Workers]:
    """Start (or connect to) the workers of ``spec`` for ``n_cases`` cases; close them on exit.

    Raises
    ------
    UsageError
        The Dask scheduler cannot be reached or the extra is not installed.
    """
    log = log or _log
    jobs = max(1, min(spec.jobs, n_cases))
    if spec.scheduler is None:
        if jobs == 1:
            yield Workers(None, 1, "this process")
            return
        # forkserver, not fork: a forked worker inherits a parent whose OpenMP or BLAS threads
        # (torch's, once an rl: policy is loaded to check it) do not exist in the child, and the
        # first parallel op in the worker waits on them for ever.
        context = multiprocessing.get_context(
            "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
        )
        if context.get_start_method() == "forkserver":
            # The fork server arms its lifeline on import (benchmarks.lifeline): it, and through
            # it the workers, die with this process even when it is killed with SIGKILL.
            context.set_forkserver_preload(["__main__", "benchmarks.lifeline"])
            with lifeline.named_parent():
                multiprocessing.forkserver.ensure_running()
        pool = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=lifeline.worker_started)
        try:
            yield Workers(pool, jobs, f"{jobs} local processes")
        except BaseException:  # Ctrl-C, SIGTERM, a failure: the cases in flight are not waited for
            _terminate(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return
    _require_distributed()
    import distributed

    with contextlib.ExitStack() as stack:
        if spec.scheduler == "local":
            cluster = stack.enter_context(
                distributed.LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True)
            )
            client = stack.enter_context(distributed.Client(cluster))
            description = f"Dask LocalCluster of {jobs} worker process{'es' if jobs > 1 else ''}"
        else:
            target = spec.scheduler
            kwargs: dict[str, Any] = {"timeout": "10s"}
            if target.endswith(".json") or Path(target).is_file():
                if not Path(target).is_file():
                    raise UsageError(f"--scheduler {target!r}: no such scheduler file")
                kwargs["scheduler_file"] = target
            else:
                kwargs["address"] = target
            try:
                client = stack.enter_context(distributed.Client(**kwargs))
            except (OSError, TimeoutError, ValueError) as err:
                raise UsageError(f"--scheduler {target!r}: cannot reach the Dask scheduler ({err})") from None
            description = f"Dask scheduler {client.scheduler.address}"
        info = client.scheduler_info()
        threads = sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values())
        dashboard = client.dashboard_link if "dashboard" in info.get("services", {}) else None
        log(f"running on {description} ({threads} worker threads)")
        if dashboard:
            log(f"Dask dashboard: {dashboard}")
        yield Workers(client.get_executor(pure=False), max(1, threads), description, dashboard)


def _terminate(pool: cf.ProcessPoolExecutor) -> None:
    """Stop the workers of ``pool`` now, in the middle of their cases."""
    stop = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if stop is not None:
        stop()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):  # no public way before 3.14
        with contextlib.suppress(OSError, ValueError):
            process.terminate()


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------- failures
@dataclass(frozen=True)
class CaseFailure:
    """A case that raised: its key, the exception's one-line summary and the worker's traceback."""

    key: str
    error: str
    traceback: str


class CaseError(Exception):
    """A case that cannot be scored, for a reason its message states in full (naming the case):
    it is reported on one line, without the worker's traceback."""


class SweepFailed(RuntimeError):
    """Some cases raised; every other case finished (and is journaled)."""

    def __init__(self, failures: list[CaseFailure], total: int):
        self.failures = failures
        self.total = total
        super().__init__(f"{len(failures)} of {total} cases failed; first: {failures[0].key}: {failures[0].error}")

    @property
    def plain(self) -> bool:
        """Every failure is a :class:`CaseError`: its message says all, no traceback is needed."""
        return all(not f.traceback for f in self.failures)

    def report(self) -> str:
        """Every failure with its key and traceback, for the command to print (one line per
        :class:`CaseError`)."""
        head = f"{len(self.failures)} of {self.total} cases failed (the others finished)"
        if self.plain:
            return head + ": " + "\n".join(f.error for f in self.failures)
        parts = [head + ":"]
        for f in self.failures:
            parts.append(f"--- case {f.key}\n{f.traceback.rstrip()}" if f.traceback else f"--- {f.error}")
        return "\n".join(parts)


@dataclass(frozen=True)
class _Raised:
    error: str
    traceback: str


def _call(fn: Callable[[T], R], case: T) -> R | _Raised:
    """Run one case on a worker; an exception comes back as a value with its traceback text."""
    try:
        return fn(case)
    except CaseError as err:
        return _Raised(str(err), "")
    except Exception as err:  # reported with the case's key by run_cases
        return _Raised(f"{type(err).__name__}: {err}", traceback.format_exc())


# ---------------------------------------------------------------------------- keys and journal
def _plain(value: Any) -> Any:
    """A case as JSON-able data (dataclasses as dicts, tuples as lists)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "item") and callable(value.item) and getattr(value, "shape", None) == ():
        return value.item()  # a numpy scalar
    return value


def case_key(fn: Callable[..., Any], case: Any) -> str:
    """The default key of a case: the function's dotted name and the case as canonical JSON."""
    return f"{fn.__module__}.{fn.__qualname__}:" + json.dumps(_plain(case), sort_keys=True, separators=(",", ":"))


def _encode(result: Any) -> Any:
    """``result`` as JSON, or raise TypeError when it holds something JSON cannot keep exactly."""

    def strict(value: Any) -> Any:
        if isinstance(value, bool) or value is None or isinstance(value, (str, int)):
            return value
        if isinstance(value, float):
            return float(value)
        if isinstance(value, (list, tuple)):
            return [strict(v) for v in value]
        if isinstance(value, dict) and all(isinstance(k, str) for k in value):
            return {k: strict(v) for k, v in value.items()}
        if hasattr(value, "item") and getattr(value, "shape", None) == ():
            return strict(value.item())
        raise TypeError(type(value).__name__)

    return strict(result)


def _normalize(result: Any) -> Any:
    """A result as the journal gives it back: JSON types when it is plain JSON, else itself."""
    try:
        return _encode(result)
    except TypeError:
        return result


@dataclass
class Journal:
    """``OUT/cases.jsonl``: one JSON line per finished case, written (and flushed) as each finishes."""

    out: Path
    done: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: The journal's line of each finished case (for error messages).
    lines: dict[str, int] = field(default_factory=dict)

    @property
    def path(self) -> Path:
        return self.out / JOURNAL

    @classmethod
    def open(cls, out: Path, resume: bool, log: Callable[[str], None] | None = None) -> Journal:
        """Read the journal to resume from it, or start a new one (removing the old) when not resuming."""
        log = log or _log
        journal = cls(out)
        try:
            out.mkdir(parents=True, exist_ok=True)
            if resume and journal.path.exists():
                journal._read(log)
            else:
                journal.path.unlink(missing_ok=True)
                shutil.rmtree(out / PICKLES, ignore_errors=True)
            if not journal.path.exists():
                journal._append({"journal": _JOURNAL_FORMAT, "git_commit": git_commit()})
        except OSError as err:
            raise UsageError(f"--out {str(out)!r}: cannot write the case journal: {err.strerror or err}") from None
        if resume:
            log(f"resuming from {journal.path}")
        return journal

    def _read(self, log: Callable[[str], None]) -> None:
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):  # a line cut by a kill: drop it, so the next line starts clean
            with self.path.open("r+b") as f:
                f.truncate(end)
            log(f"{self.path}: dropped an unfinished last line")
        for number, line in enumerate(data[:end].splitlines(), 1):
            try:
                entry = json.loads(line)
            except ValueError:
                log(f"{self.path}: line {number} is not JSON; ignored")
                continue
            if isinstance(entry, dict) and "journal" in entry and "key" not in entry:
                if entry["journal"] != _JOURNAL_FORMAT:
                    raise UsageError(f"{self.path}:{number}: not a {_JOURNAL_FORMAT!r}; {_START_OVER}")
                commit, now = entry.get("git_commit"), git_commit()
                if number == 1 and commit != now:
                    log(f"warning: resuming cases computed at commit {commit} with the code at {now}")
                continue
            if isinstance(entry, dict) and "key" in entry:
                self._check_entry(entry, number)
                self.done[entry["key"]] = entry
                self.lines[entry["key"]] = number
            else:
                raise UsageError(f"{self.path}:{number}: not a case of the journal (no key); {_START_OVER}")

    def _check_entry(self, entry: dict[str, Any], number: int) -> None:
        """UsageError naming the line unless ``entry`` is ``{"key": str, "result": ...}`` or a pickle's."""
        where = f"{self.path}:{number}"
        if not isinstance(entry["key"], str):
            raise UsageError(f"{where}: the case key is not a string; {_START_OVER}")
        if ("result" in entry) == ("pickle" in entry) or set(entry) - {"key", "result", "pickle"}:
            raise UsageError(f"{where}: expected a key with a result or a pickle, got {sorted(entry)}; {_START_OVER}")
        name = entry.get("pickle")
        if "pickle" in entry and not (
            isinstance(name, str) and name.startswith(f"{PICKLES}/") and "/" not in name[len(PICKLES) + 1 :]
        ):
            raise UsageError(f"{where}: {name!r} is not a pickle of this journal; {_START_OVER}")

    def result(self, key: str, check: Callable[[Any], None] | None = None) -> Any:
        """The stored result of a finished case; UsageError naming the line when it cannot be read
        or ``check(result)`` refuses it (raises ValueError, TypeError, KeyError or IndexError)."""
        entry = self.done[key]
        where = f"{self.path}:{self.lines.get(key, '?')}"
        if "pickle" in entry:
            try:
                with (self.out / entry["pickle"]).open("rb") as f:
                    value = pickle.load(f)  # written by this module, in the user's own output folder
            except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError, IndexError) as err:
                raise UsageError(f"{where}: cannot read {entry['pickle']}: {err}; {_START_OVER}") from None
        else:
            value = entry["result"]
        if check is not None:
            try:
                check(value)
            except (ValueError, TypeError, KeyError, IndexError) as err:
                raise UsageError(f"{where}: not a result of this command: {err}; {_START_OVER}") from None
        return value

    def add(self, key: str, result: Any) -> Any:
        """Journal one finished case; returns the result as a later resume reads it back."""
        try:
            entry: dict[str, Any] = {"key": key, "result": _encode(result)}
        except TypeError:
            name = hashlib.sha256(key.encode()).hexdigest()[:20] + ".pickle"
            folder = self.out / PICKLES
            folder.mkdir(exist_ok=True)
            partial = folder / (name + ".partial")
            with partial.open("wb") as f:
                pickle.dump(result, f, protocol=pickle.HIGHEST_PROTOCOL)
                f.flush()
                os.fsync(f.fileno())
            os.replace(partial, folder / name)
            entry = {"key": key, "pickle": f"{PICKLES}/{name}"}
        self._append(entry)
        return entry["result"] if "result" in entry else result

    def _append(self, entry: dict[str, Any]) -> None:
        line = json.dumps(entry, separators=(",", ":")) + "\n"
        with self.path.open("a", encoding="utf-8") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())


_START_OVER = "run without --resume to start a new journal"


def check_rows(rows: Any, columns: Iterable[str], numbers: Iterable[str] = ()) -> None:
    """Raise ValueError unless ``rows`` is a list of dicts that hold every key of ``columns``,
    with a number (or None) at every key of ``numbers``: the check of a command's journaled rows."""
    if not isinstance(rows, list):
        raise ValueError(f"expected a list of rows, got {type(rows).__name__}")
    columns, numbers = tuple(columns), tuple(numbers)
    for row in rows:
        if not isinstance(row, dict):
            raise ValueError(f"expected rows as objects, got {type(row).__name__}")
        missing = [c for c in columns if c not in row]
        if missing:
            raise ValueError(f"a row has no {', '.join(missing)}")
        for name in numbers:
            value = row[name]
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise ValueError(f"a row's {name} is not a number: {value!r}")


def check_pair(result: Any, rows: Callable[[Any], None], extra: type | tuple[type, ...]) -> None:
    """Raise ValueError unless ``result`` is ``(rows, extra)``: ``rows(result[0])`` passes and
    ``result[1]`` is None or of type ``extra`` (the results of table2's and vibration's cases)."""
    if not isinstance(result, (list, tuple)) or len(result) != 2:
        raise ValueError(f"expected a pair (rows, extra), got {type(result).__name__}")
    rows(result[0])
    if result[1] is not None and not isinstance(result[1], extra):
        raise ValueError(f"expected None or {extra} beside the rows, got {type(result[1]).__name__}")


# ---------------------------------------------------------------------------- the sweep
@dataclass
class _Pending(Generic[T]):
    index: int
    key: str
    case: T


def run_cases(
    fn: Callable[[T], R],
    cases: Iterable[T],
    executor: ExecutorSpec | Workers,
    *,
    key: Callable[[T], str] | None = None,
    total: int | None = None,
    out: Path | None = None,
    resume: bool = False,
    progress: bool = True,
    desc: str = "cases",
    unit: str = "case",
    journal: Journal | None = None,
    check: Callable[[Any], None] | None = None,
) -> list[R]:
    """``[fn(case) for case in cases]`` on ``executor``, in case order, with a tqdm bar.

    Parameters
    ----------
    fn : callable
        A module-level function (it is pickled by reference to the workers), pure in its case.
    cases : iterable
        Streamed: at most a few cases per worker are in flight, so a long sweep is never built
        up front.
    executor : ExecutorSpec or Workers
        Where to run: a spec (workers are started and closed here) or already open workers.
    key : callable, optional
        ``key(case) -> str``, unique per case; default :func:`case_key`.
    total : int, optional
        The number of cases (needed when ``cases`` has no ``len``).
    out : Path, optional
        Journal every finished case to ``out/cases.jsonl`` (see the module doc).
    resume : bool
        Skip the cases already in the journal, taking their stored results.
    progress : bool
        Show the tqdm bar.
    journal : Journal, optional
        An open journal to share between several sweeps of one command (instead of ``out``).
    check : callable, optional
        ``check(result)`` raises ValueError or TypeError unless a result read back from the
        journal has the shape ``fn`` returns (:func:`check_rows`); a journaled result it refuses
        is a UsageError naming the journal's line.

    Returns
    -------
    list
        The results in case order. A result that is plain JSON comes back as JSON types (tuples
        as lists, numpy scalars as Python numbers), journaled or not, resumed or not; any other
        result (arrays) comes back as it is.

    Raises
    ------
    SweepFailed
        After every other case finished, when some cases raised.
    UsageError
        A journaled result cannot be read back or ``check`` refuses it.
    """
    if total is None:
        if not isinstance(cases, Sized):
            raise TypeError("run_cases needs total= when cases has no len()")
        total = len(cases)
    key = key or (lambda case: case_key(fn, case))
    own_journal = journal is None and out is not None
    if journal is None and out is not None:
        journal = Journal.open(out, resume)
    resumed = 0
    results: dict[int, Any] = {}
    failures: list[CaseFailure] = []
    seen: set[str] = set()
    with contextlib.ExitStack() as stack:
        workers = executor if isinstance(executor, Workers) else stack.enter_context(open_workers(executor, total))
        bar = stack.enter_context(tqdm(total=total, desc=desc, unit=unit, disable=not progress, file=sys.stderr))

        def finish(item: _Pending[T], value: Any) -> None:
            if isinstance(value, _Raised):
                failures.append(CaseFailure(item.key, value.error, value.traceback))
            else:
                results[item.index] = journal.add(item.key, value) if journal is not None else _normalize(value)
            bar.update()

        def todo() -> Iterator[_Pending[T]]:
            nonlocal resumed
            for index, case in enumerate(cases):
                k = key(case)
                if k in seen:
                    raise ValueError(f"two cases have the same key {k!r}")
                seen.add(k)
                if journal is not None and k in journal.done:
                    results[index] = journal.result(k, check)
                    resumed += 1
                    bar.update()
                    continue
                yield _Pending(index, k, case)

        if workers.executor is None:
            for item in todo():
                finish(item, _call(fn, item.case))
        else:
            window = WINDOW * workers.size
            running: dict[cf.Future[Any], _Pending[T]] = {}
            stream = todo()
            exhausted = False
            while running or not exhausted:
                while not exhausted and len(running) < window:
                    pending = next(stream, None)
                    if pending is None:
                        exhausted = True
                        break
                    running[workers.executor.submit(_call, fn, pending.case)] = pending
                if not running:
                    break
                finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
                for future in finished:
                    item = running.pop(future)
                    try:
                        value = future.result()
                    except Exception as err:  # the worker itself died (killed, out of memory)
                        value = _Raised(f"{type(err).__name__}: {err}", "".join(traceback.format_exception(err)))
                    finish(item, value)
    if resume and journal is not None:
        others = len(set(journal.done) - seen) if own_journal else 0
        _log(
            f"resumed {resumed} of {total} cases from {journal.path}"
            + (f" ({others} journaled cases are not cases of this run)" if others else "")
        )
    if len(seen) != total:
        raise ValueError(f"run_cases was told total={total} but got {len(seen)} cases")
    if failures:
        raise SweepFailed(failures, total)
    return [results[i] for i in range(total)]


__all__ = [
    "CaseError",
    "CaseFailure",
    "ExecutorOptions",
    "ExecutorSpec",
    "Journal",
    "SweepFailed",
    "Workers",
    "case_key",
    "check_pair",
    "check_rows",
    "executor_from_args",
    "open_workers",
    "run_cases",
]
