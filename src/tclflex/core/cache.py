"""The on-disk cache of computed arrays (the learned forecasts of a district, keyed by the weights' and the data's
fingerprint).

It lives under the platform's user cache folder (``platformdirs.user_cache_dir("tclflex")``: ``~/.cache/tclflex``
on Linux, honouring ``XDG_CACHE_HOME``), or under ``TCLFLEX_CACHE_DIR`` when that is set. It is bounded: after
each write the least recently used entries are removed until the whole cache is at most ``TCLFLEX_CACHE_MAX_MB``
megabytes (default 1024; 0 switches caching off). An entry that does not read back as a finite array of the
expected shape is deleted and recomputed, never trusted. ``tclflex cache info`` shows it and ``tclflex cache
clear`` empties it.
"""

from __future__ import annotations

import contextlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray

log = logging.getLogger(__name__)

CACHE_DIR_ENV = "TCLFLEX_CACHE_DIR"
CACHE_MAX_MB_ENV = "TCLFLEX_CACHE_MAX_MB"
DEFAULT_MAX_MB = 1024.0
SUFFIX = ".npy"


def cache_root() -> Path:
    """The cache's folder (not created)."""
    override = os.environ.get(CACHE_DIR_ENV)
    if override:
        return Path(override)
    import platformdirs

    return Path(platformdirs.user_cache_dir("tclflex", appauthor=False))


def max_bytes() -> int:
    """The cache's size bound in bytes, from ``TCLFLEX_CACHE_MAX_MB`` (a ConfigError when it is not a number >= 0)."""
    text = os.environ.get(CACHE_MAX_MB_ENV)
    if not text:
        return int(DEFAULT_MAX_MB * 2**20)
    try:
        megabytes = float(text)
    except ValueError:
        megabytes = -1.0
    if not megabytes >= 0:  # also NaN
        raise ConfigError(f"{CACHE_MAX_MB_ENV}={text!r}: must be a number of megabytes >= 0")
    return int(megabytes * 2**20)


def _entry(kind: str, key: str) -> Path:
    return cache_root() / kind / f"{key}{SUFFIX}"


def _entries(root: Path) -> list[Path]:
    return [p for p in root.rglob(f"*{SUFFIX}") if p.is_file()] if root.is_dir() else []


def load_array(kind: str, key: str, shape: tuple[int, ...]) -> FloatArray | None:
    """The cached array, or None when there is none. An entry that is unreadable, of another shape or type, not
    finite or all zeros is deleted (with a warning) and None returned, so that the caller computes it again."""
    path = _entry(kind, key)
    if not path.is_file():
        return None
    try:
        values = np.load(path, allow_pickle=False)
        good = (
            values.shape == shape
            and values.dtype.kind == "f"
            and bool(np.isfinite(values).all())
            and bool(np.any(values != 0))
        )
    except (OSError, ValueError, EOFError):
        good = False
    if good:
        with contextlib.suppress(OSError):
            os.utime(path)  # recently used: pruned last
        return np.asarray(values)
    log.warning(f"{path}: a damaged cache entry; deleted, it is computed again")
    with contextlib.suppress(OSError):
        path.unlink()
    return None


def store_array(kind: str, key: str, values: FloatArray) -> None:
    """Write an entry atomically, then prune the cache to its bound; a cache that cannot be written (a read-only
    home) is skipped silently: the array is computed again next time."""
    limit = max_bytes()
    if limit == 0:  # caching switched off
        return
    path = _entry(kind, key)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{SUFFIX}")
        np.save(tmp, values)
        os.replace(tmp, path)
    except OSError as error:
        log.debug(f"cache not written ({error})")
        return
    prune(limit, keep=path)


def prune(limit_bytes: int, keep: Path | None = None) -> int:
    """Remove the least recently used entries until the cache holds at most ``limit_bytes`` (never ``keep``, the
    entry just written); returns the bytes removed."""
    entries = []
    for path in _entries(cache_root()):
        with contextlib.suppress(OSError):
            stat = path.stat()
            entries.append((stat.st_mtime, stat.st_size, path))
    total = sum(size for _, size, _ in entries)
    removed = 0
    for _, size, path in sorted(entries, key=lambda e: e[0]):
        if total <= limit_bytes:
            break
        if path == keep:
            continue
        with contextlib.suppress(OSError):
            path.unlink()
            total -= size
            removed += size
    return removed


@dataclass(frozen=True)
class CacheInfo:
    """What the cache holds: its folder, bound, and the entries' count and bytes per kind."""

    root: Path
    limit_bytes: int
    kinds: dict[str, tuple[int, int]]

    @property
    def n_entries(self) -> int:
        return sum(n for n, _ in self.kinds.values())

    @property
    def n_bytes(self) -> int:
        return sum(b for _, b in self.kinds.values())


def cache_info() -> CacheInfo:
    root = cache_root()
    kinds: dict[str, tuple[int, int]] = {}
    for path in _entries(root):
        kind = path.parent.relative_to(root).as_posix()
        n, size = kinds.get(kind, (0, 0))
        with contextlib.suppress(OSError):
            kinds[kind] = (n + 1, size + path.stat().st_size)
    return CacheInfo(root, max_bytes(), kinds)


def clear_cache() -> int:
    """Delete every entry (and the folders left empty; nothing else under the cache folder, which may be one the
    user named); returns the bytes the entries held."""
    root = cache_root()
    removed = prune(-1)
    for folder in (
        sorted((p for p in root.rglob("*") if p.is_dir()), key=lambda p: -len(p.parts)) if root.is_dir() else []
    ):
        with contextlib.suppress(OSError):
            folder.rmdir()  # only when empty
    return removed
