"""Helper processes that die with the command that started them, however it dies (SIGKILL included).

A ``--jobs N`` command starts a fork server, which forks the workers, and a resource tracker.
Killed with SIGKILL, the command runs no clean-up; without a lifeline its workers and fork server
would be reparented to PID 1 and live on. So:

- the fork server imports this module at its start (``set_forkserver_preload``) and, finding
  itself a child of the command that named itself in :data:`ENV`, asks the kernel for SIGKILL
  when that command dies (Linux ``prctl(PR_SET_PDEATHSIG)``);
- each worker, in its pool initializer (:func:`worker_started`), does the same towards the fork
  server (its parent), and leaves Ctrl-C to the command, which stops the workers itself;
- the resource tracker exits by itself once every process holding its pipe is gone.

Where ``prctl`` is missing (not Linux), a daemon thread polls ``os.getppid()`` every
:data:`POLL` seconds instead and exits the process when its parent has changed.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import threading
import time
from collections.abc import Iterator

#: The environment variable through which a command names itself to the fork server it starts.
ENV = "FLEXARM_LIFELINE_PARENT"
#: Seconds between two looks at the parent where the kernel cannot signal its death.
POLL = 0.5
_PR_SET_PDEATHSIG = 1

#: The pid of the process that armed its lifeline on import (the fork server), inherited by the
#: workers it forks; None elsewhere.
armed_in: int | None = None


def die_with_parent(parent: int) -> None:
    """End this process (SIGKILL) as soon as its parent ``parent`` dies; at once if it already has.

    Parameters
    ----------
    parent : int
        The pid this process was started by; if its parent is already another process (it was
        reparented because ``parent`` died before this call), the process exits now.
    """
    if not _pdeathsig(signal.SIGKILL):
        threading.Thread(target=_watch, args=(parent,), name="lifeline", daemon=True).start()
    if os.getppid() != parent:  # died before the signal was armed: nobody would send it
        os._exit(1)


def _pdeathsig(signum: int) -> bool:
    """Ask the kernel for ``signum`` when the parent dies; False where that cannot be done."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(POLL)
    os._exit(1)


def worker_started() -> None:
    """The initializer of every local worker: die with the fork server; Ctrl-C is the command's to handle."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(armed_in if armed_in is not None else os.getppid())


@contextlib.contextmanager
def named_parent() -> Iterator[None]:
    """While open, child processes started from here learn that this process is their command (:data:`ENV`)."""
    previous = os.environ.get(ENV)
    os.environ[ENV] = str(os.getpid())
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(ENV, None)
        else:
            os.environ[ENV] = previous


def _arm_on_import() -> None:
    global armed_in
    named = os.environ.get(ENV, "")
    if named.isdigit() and int(named) == os.getppid():
        die_with_parent(int(named))
        armed_in = os.getpid()


_arm_on_import()
