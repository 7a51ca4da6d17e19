"""Helpers for tests that need a district folder of the ``--data DIR`` layout."""

from __future__ import annotations

import tarfile
from importlib import resources
from pathlib import Path


def extract_zone(zone: int, folder: Path) -> Path:
    """Unpack a bundled zone into ``folder`` (the same files a user's district folder holds)."""
    folder.mkdir(parents=True, exist_ok=True)
    archive = resources.files("tclflex.data").joinpath("zones", f"zone_{zone}.tar.xz")
    with resources.as_file(archive) as path, tarfile.open(path, "r:xz") as tar:
        tar.extractall(folder, filter="data")
    return folder


def edit_cell(path: Path, row: int, column: str, value: str) -> None:
    """Set the cell at 1-based data ``row`` of ``column`` in a CSV written without quoting."""
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[row].split(",")
    cells[header.index(column)] = value
    lines[row] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
