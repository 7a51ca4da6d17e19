"""Where a figure came from: the package's version, the git commit of the source tree it ran from (when tclflex
runs from a checkout, with whether that tree had uncommitted changes), the machine and the time. Every pass of
``tclflex run`` / ``reproduce`` records it in its ``result.json`` (key ``made``), and the report of ``tclflex
reproduce`` names the commits its passes were made at, so a results table carries its own stamp."""

from __future__ import annotations

import functools
import os
import platform
import subprocess
import time
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Any


def machine() -> str:
    """This machine in a few words: architecture, cores, Python, system."""
    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


@functools.cache
def source_commit() -> str | None:
    """The short commit of the checkout tclflex is imported from, ``+changes`` appended when tracked files differ
    from it; ``None`` when tclflex is not imported from a git checkout (an installed wheel) or git is missing."""
    root = Path(__file__).resolve().parents[3]
    if not (root / ".git").exists():
        return None
    try:

        def git(*args: str) -> str:
            done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
            if done.returncode != 0:
                raise OSError(done.stderr.strip())
            return done.stdout.strip()

        commit = git("rev-parse", "--short=10", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+changes" if dirty else "")


def provenance() -> dict[str, Any]:
    """The stamp of a result made now: ``{"tclflex", "commit", "machine", "finished"}``."""
    from tclflex import __version__

    return {
        "tclflex": __version__,
        "commit": source_commit(),
        "machine": machine(),
        "finished": time.strftime("%Y-%m-%d %H:%M %Z"),
    }


def describe_commits(stamps: Iterable[dict[str, Any] | None]) -> str:
    """The commits a set of results was made at, most frequent first, e.g. ``"3f2a9c01de (40 passes), not
    recorded (8)"``; a result without a stamp (made before tclflex recorded one) counts as "not recorded"."""
    counts = Counter(
        (s.get("commit") or f"tclflex {s.get('tclflex')} (no checkout)") if s else "not recorded" for s in stamps
    )
    return ", ".join(f"{commit} ({n} pass{'es' if n != 1 else ''})" for commit, n in counts.most_common())
