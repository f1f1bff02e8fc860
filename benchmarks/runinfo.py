"""What every benchmark run writes beside its results: ``config.json``, tidy CSV files and figures."""

from __future__ import annotations

import argparse
import csv
import json
import platform
import subprocess
import sys
from collections.abc import Iterable, Mapping
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGES = ("flexarm", "numpy", "scipy", "gymnasium", "control", "matplotlib", "stable-baselines3", "torch")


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


def write_config(out: Path, args: argparse.Namespace | Mapping[str, Any], **extra: Any) -> Path:
    """Write ``out/config.json``: arguments, package versions, git commit, command line and ``extra``."""
    out.mkdir(parents=True, exist_ok=True)
    arguments = vars(args) if isinstance(args, argparse.Namespace) else dict(args)
    arguments = {k: v for k, v in arguments.items() if not k.startswith("_")}
    config = {
        "arguments": _jsonable(arguments),
        "command": " ".join(["flexarm", *sys.argv[1:]]) if sys.argv else None,
        "versions": versions(),
        "git_commit": git_commit(),
        "platform": platform.platform(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        **{k: _jsonable(v) for k, v in extra.items()},
    }
    path = out / "config.json"
    path.write_text(json.dumps(config, indent=2) + "\n")
    return path


def write_csv(path: Path, rows: Iterable[Mapping[str, Any]], columns: list[str] | None = None) -> Path:
    """Write tidy rows (one observation each) to ``path``; columns default to the first row's keys."""
    rows = list(rows)
    if columns is None:
        columns = list(rows[0]) if rows else []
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
