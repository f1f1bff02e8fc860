"""The development setup is exactly the lock: every package that ``requirements-dev.txt`` names is
installed at the lock's version, and the lock itself names versions only (no index, no path).

The version check runs only in the locked setup: ``make test`` sets ``FLEXARM_LOCK`` to the lock
it installed from. A user's ``pip install flexarm`` keeps the ranges of ``pyproject.toml``.
"""

from __future__ import annotations

import os
import re
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?==([^\s;]+)\s*(;.*)?$")


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _pins(path: Path) -> dict[str, str]:
    pins = {}
    for number, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        match = PIN.match(line)
        assert match, f"{path.name}:{number}: not an exact pin: {raw!r}"
        pins[_canonical(match.group(1))] = match.group(3)
    return pins


def test_the_lock_names_exact_versions_only():
    lock = ROOT / "requirements-dev.txt"
    text = lock.read_text()
    assert not re.search(r"^\s*-", text, re.MULTILINE), "the lock carries an option line (index URL, find-links)"
    assert "file:" not in text and "://" not in text, "the lock carries a path or a URL"
    pins = _pins(lock)
    assert pins["torch"] == "2.13.0+cpu"  # the CPU build, not a multi-gigabyte CUDA one
    for package in ("gymnasium", "numpy", "scipy", "control", "stable-baselines3", "mypy", "ruff", "distributed"):
        assert package in pins, f"{package} is not locked"


@pytest.mark.skipif(not os.environ.get("FLEXARM_LOCK"), reason="the locked setup only (make test sets FLEXARM_LOCK)")
def test_the_installed_versions_are_the_locks():
    lock = Path(os.environ["FLEXARM_LOCK"])
    pins = _pins(lock if lock.is_absolute() else ROOT / lock)
    installed = {_canonical(d.metadata["Name"]): d.version for d in metadata.distributions()}
    missing = sorted(name for name in pins if name not in installed)
    wrong = {
        name: (installed[name], pins[name]) for name in pins if name in installed and installed[name] != pins[name]
    }
    assert not missing, f"locked but not installed: {missing}"
    assert not wrong, f"installed (got, locked): {wrong}"
