"""What every benchmark run writes beside its results: ``config.json``, tidy CSV files and figures.

Every command writes through :func:`staged_output`: its files go to a temporary folder
``OUT/.incomplete-<pid>-<random>/`` and are moved into ``OUT`` only when the command has
finished, ``config.json`` last. An interrupted or failed run therefore leaves the previous
run's outputs untouched; after a hard kill (SIGKILL, power loss) its partial files stay in the
``.incomplete-…`` folder, which the next run into the same ``OUT`` removes. ``config.json``
lists the files of its run (``files``), so that files of an older run that the new one does not
write (a figure of an option not given this time) are removed rather than left beside it.

One run at a time writes into an ``OUT``: :func:`staged_output` holds an exclusive ``flock`` on
the folder for as long as the command runs (its case journal included), and a second run into the
same folder is refused at once (``another run (pid N) is writing to OUT``). The kernel drops the
lock when its holder dies, however it dies, so that ``--resume`` after a SIGKILL is never refused.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import fcntl
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

from benchmarks.argtypes import UsageError

PACKAGES = (
    "flexarm",
    "numpy",
    "scipy",
    "gymnasium",
    "control",
    "matplotlib",
    "stable-baselines3",
    "torch",
    "distributed",
)


def git_commit(path: Path | None = None) -> str | None:
    """The checkout's commit (with ``-dirty`` when the tree has changes), or None outside git."""
    cwd = path or Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("-dirty" if dirty else "")


#: the checkout's commit when the running command started (:func:`mark_start`)
_START: dict[str, str | None] = {}


def mark_start() -> None:
    """Record the checkout's commit now, at a command's start: the code the run imports.

    :func:`write_config` writes it instead of the commit checked out when the run ends (a long run
    outlives commits made meanwhile). The ``flexarm`` entry point calls it before each command.
    """
    _START["commit"] = git_commit()


def run_commit() -> str | None:
    """The commit of :func:`mark_start`, or the checkout's now when no command marked one."""
    return _START["commit"] if "commit" in _START else git_commit()


def versions() -> dict[str, str | None]:
    """Installed versions of the packages a run depends on (None when absent)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return repr(value)


def write_config(out: Path, args: Any, **extra: Any) -> Path:
    """Write ``out/config.json``: arguments, package versions, git commit, command line and ``extra``.

    ``args`` is a command's config dataclass, parsed arguments or a mapping. Under
    :func:`staged_output` it also lists the run's files (``files``) when they move into place.
    """
    out.mkdir(parents=True, exist_ok=True)
    if dataclasses.is_dataclass(args) and not isinstance(args, type):
        arguments = {f.name: getattr(args, f.name) for f in dataclasses.fields(args)}
    else:
        arguments = vars(args) if isinstance(args, argparse.Namespace) else dict(args)
    arguments = {k: v for k, v in arguments.items() if not k.startswith("_")}
    config = {
        "arguments": _jsonable(arguments),
        "command": " ".join(["flexarm", *sys.argv[1:]]) if sys.argv else None,
        "versions": versions(),
        "git_commit": run_commit(),
        "platform": platform.platform(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        **{k: _jsonable(v) for k, v in extra.items()},
    }
    path = out / "config.json"
    path.write_text(json.dumps(config, indent=2) + "\n")
    return path


def write_csv(path: Path, rows: Iterable[Mapping[str, Any]], columns: list[str] | None = None) -> Path:
    """Write tidy rows (one observation each) to ``path``; columns default to the first row's keys.

    Raises
    ------
    ValueError
        Two columns have one name (a reader would keep only one of them), or a row has a key
        that is not a column.
    """
    rows = list(rows)
    if columns is None:
        columns = list(rows[0]) if rows else []
    twice = sorted({c for c in columns if columns.count(c) > 1})
    if twice:
        raise ValueError(f"{path.name}: two columns named {', '.join(map(repr, twice))}")
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    return path


def write_figure(fig: Any, path: Path, dpi: int = 110) -> Path:
    """Lay out, save (PNG at ``dpi``) and close a matplotlib figure; returns ``path``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


INCOMPLETE = ".incomplete-"
#: Files in OUT that belong to the case journal of :mod:`benchmarks.parallel`, not to a run's outputs.
JOURNAL_FILES = ("cases.jsonl", "cases")


@contextlib.contextmanager
def staged_output(out: Path) -> Iterator[Path]:
    """Give a command a temporary folder inside ``out``; move its files into ``out`` when it is done.

    Parameters
    ----------
    out : Path
        The command's ``--out``; created if missing.

    Yields
    ------
    Path
        The folder to write every output file into (flat: files only).

    Raises
    ------
    UsageError
        ``out`` cannot be created or written, or another run is writing to it (before the
        command does any work).
    """
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock = os.open(out, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))  # not inherited by workers
    except OSError as err:
        raise UsageError(f"--out {str(out)!r} cannot be written: {err.strerror or err}") from None
    try:
        _lock(lock, out)
        try:
            _remove_stale(out)
            tmp = Path(tempfile.mkdtemp(prefix=f"{INCOMPLETE}{os.getpid()}-", dir=out))
        except OSError as err:
            raise UsageError(f"--out {str(out)!r} cannot be written: {err.strerror or err}") from None
        try:
            yield tmp
            _move_into_place(tmp, out)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    finally:
        os.close(lock)  # releases the flock


def _lock(fd: int, out: Path) -> None:
    """Take the exclusive lock of ``out`` (its open folder ``fd``) or raise UsageError naming its holder."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holders = [p.name[len(INCOMPLETE) :].split("-", 1)[0] for p in out.glob(f"{INCOMPLETE}*") if p.is_dir()]
        alive = sorted(h for h in holders if h.isdigit() and _alive(int(h)))
        who = f"pid {', '.join(alive)}" if alive else "pid unknown"
        raise UsageError(
            f"another run ({who}) is writing to {out}; wait for it to finish or choose another --out"
        ) from None


def _remove_stale(out: Path) -> None:
    """Remove the ``.incomplete-<pid>-…`` folders of runs that are no longer running."""
    for path in out.glob(f"{INCOMPLETE}*"):
        pid = path.name[len(INCOMPLETE) :].split("-", 1)[0]
        if path.is_dir() and not (pid.isdigit() and _alive(int(pid))):
            shutil.rmtree(path, ignore_errors=True)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _move_into_place(tmp: Path, out: Path) -> None:
    names = sorted(p.name for p in tmp.iterdir())
    if any((tmp / n).is_dir() for n in names):
        raise RuntimeError(f"staged_output takes files only, found folders in {tmp}")
    config = tmp / "config.json"
    if config.exists():
        data = json.loads(config.read_text())
        data["files"] = names
        config.write_text(json.dumps(data, indent=2) + "\n")
    previous = out / "config.json"
    stale: set[str] = set()
    if previous.exists():
        try:
            old = json.loads(previous.read_text()).get("files", [])
            stale = {n for n in old if isinstance(n, str) and "/" not in n and n not in names}
        except (ValueError, AttributeError):
            stale = set()
    for name in sorted(stale - set(JOURNAL_FILES)):
        (out / name).unlink(missing_ok=True)
    for name in [n for n in names if n != "config.json"] + (["config.json"] if config.exists() else []):
        os.replace(tmp / name, out / name)
