"""The forecast cache: under TCLFLEX_CACHE_DIR (or the user cache folder), bounded by TCLFLEX_CACHE_MAX_MB with
the least recently used entries removed first, shown and cleared by ``tclflex cache``, never deleting anything
that is not an entry."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from tclflex.app import cli
from tclflex.core import cache


@pytest.fixture()
def root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("TCLFLEX_CACHE_DIR", str(tmp_path / "c"))
    return tmp_path / "c"


def test_bounded_least_recently_used(root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    block = np.ones((128, 1024))  # 1 MiB of float64 (+ the .npy header)
    monkeypatch.setenv("TCLFLEX_CACHE_MAX_MB", "3.5")
    for k in range(3):
        cache.store_array("forecasts", f"k{k}", block * (k + 1))
        os.utime(root / "forecasts" / f"k{k}.npy", (1000 + k, 1000 + k))  # k0 oldest
    assert cache.load_array("forecasts", "k0", block.shape) is not None  # read: now the most recent
    cache.store_array("forecasts", "k3", block * 4)  # 4 MiB > 3.5: the least recently used (k1) goes
    names = sorted(p.name for p in (root / "forecasts").iterdir())
    assert names == ["k0.npy", "k2.npy", "k3.npy"]
    np.testing.assert_array_equal(cache.load_array("forecasts", "k3", block.shape), block * 4)
    info = cache.cache_info()
    assert info.n_entries == 3 and info.kinds["forecasts"][0] == 3 and info.limit_bytes == int(3.5 * 2**20)
    monkeypatch.setenv("TCLFLEX_CACHE_MAX_MB", "1.5")
    cache.store_array("forecasts", "k4", block * 2)  # the one just written stays, the others go
    assert [p.name for p in (root / "forecasts").iterdir()] == ["k4.npy"]
    monkeypatch.setenv("TCLFLEX_CACHE_MAX_MB", "0")  # off: nothing written
    cache.store_array("forecasts", "k5", block)
    assert cache.load_array("forecasts", "k5", block.shape) is None


def test_clear_removes_entries_only(root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cache.store_array("forecasts", "a", np.ones((4, 2, 12, 4)))
    (root / "keep.txt").write_text("a file of the user's")
    assert cli.main(["cache", "info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["root"] == str(root) and info["entries"] == 1 and info["bytes"] > 1500
    assert cli.main(["cache", "clear"]) == 0
    assert "removed" in capsys.readouterr().out
    assert sorted(p.name for p in root.rglob("*")) == ["keep.txt"]
    assert cli.main(["cache", "info"]) == 0
    assert "0 entries" in capsys.readouterr().out


def test_bad_bound_is_one_line(root: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("TCLFLEX_CACHE_MAX_MB", "lots")
    assert cli.main(["cache", "info"]) == 2
    assert capsys.readouterr().err.strip() == (
        "tclflex: error: TCLFLEX_CACHE_MAX_MB='lots': must be a number of megabytes >= 0"
    )


def test_default_folder_is_the_user_cache(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("TCLFLEX_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_root() == tmp_path / "xdg" / "tclflex"
