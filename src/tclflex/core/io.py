"""Files written whole or not at all."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from tclflex.core.errors import ConfigError, TclflexError


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file beside it and a rename: a reader (or a run killed
    midway) sees the old file or the new one, never a part of it."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def read_text(path: Path, error: type[TclflexError], kind: str, encoding: str = "utf-8") -> str:
    """The text of ``path``; ``error`` with one line naming the file where it is missing, unreadable or not text
    (``kind``: what the file should be, e.g. "an actions CSV")."""
    try:
        return Path(path).read_text(encoding=encoding)
    except FileNotFoundError:
        raise error(f"{path}: file not found") from None
    except OSError as exc:
        raise error(f"{path}: cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a text file ({kind} is text)") from None


def _probe_writable(folder: Path, what: str) -> None:
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise ConfigError(f"{what} {folder}: not writable ({exc.strerror or exc})") from None


def _nearest_existing(path: Path) -> Path:
    probe = path.absolute()
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return probe


def check_output_dir(path: Path, what: str = "output folder") -> None:
    """Fail early (ConfigError) where ``path`` cannot be an output folder: a file is there, or the folder (or the
    nearest folder above it that exists, where it is to be created) is not writable. Creates nothing."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{what} {path}: a file is there, not a folder")
    base = _nearest_existing(path)
    if not base.is_dir():
        raise ConfigError(f"{what} {path}: {base} is a file, not a folder")
    _probe_writable(base, what)


def check_output_file(path: Path, what: str = "output file") -> None:
    """Fail early (ConfigError) where ``path`` cannot be written: a folder is there, or its folder (or the nearest
    one above it that exists) is not writable. Creates nothing."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{what} {path}: a folder is there, not a file")
    check_output_dir(path.parent, f"{what} {path}: its folder")
