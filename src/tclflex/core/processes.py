"""Worker processes that never outlive the run that started them, and signals that stop a run cleanly.

The command line turns SIGTERM (and SIGINT, Ctrl-C) into :class:`Interrupted` in the main process: the run
stops its workers, keeps what is complete on disk and exits with one line; a second signal exits at once. A
worker process asks the kernel to kill it when its parent dies (``die_with_parent``, Linux's
``PR_SET_PDEATHSIG``), so a parent killed by SIGKILL leaves no worker behind, and ignores SIGINT (the parent
handles Ctrl-C for the whole group).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from collections.abc import Iterable
from types import FrameType
from typing import Any

_PR_SET_PDEATHSIG = 1


class Interrupted(BaseException):
    """SIGTERM or SIGINT reached the main process (a BaseException, so that no ``except Exception`` keeps it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _on_signal(signum: int, frame: FrameType | None) -> None:
    signal.signal(signal.SIGTERM, _exit_now)
    signal.signal(signal.SIGINT, _exit_now)
    raise Interrupted(signum)


def _exit_now(signum: int, frame: FrameType | None) -> None:
    os.write(2, f"tclflex: {signal.Signals(signum).name} again: exiting at once\n".encode())
    os._exit(128 + signum)


def install_signal_handlers() -> None:
    """SIGTERM and SIGINT raise :class:`Interrupted` in the main thread; a second one exits at once."""
    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)


def die_with_parent() -> None:
    """In a worker process: be killed when the parent dies (Linux), and leave Ctrl-C to the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass
        if os.getppid() == 1:  # the parent died before the request took effect
            os._exit(1)


def terminate(processes: Iterable[Any], timeout_s: float = 5.0) -> None:
    """Stop worker processes (``multiprocessing.Process``): SIGTERM, then SIGKILL after ``timeout_s``."""
    procs = [p for p in processes if p.is_alive()]
    for p in procs:
        p.terminate()
    for p in procs:
        p.join(timeout=timeout_s)
        if p.is_alive():
            p.kill()
            p.join()
