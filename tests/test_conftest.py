"""The suite's rule that a skip fails the run holds for a module skipped at collection too (a module-level
``pytest.importorskip`` of a package that is not installed), not only for a skipped test."""

from __future__ import annotations

from pathlib import Path

import pytest

CONFTEST = (Path(__file__).parent / "conftest.py").read_text()


@pytest.mark.parametrize(
    "module",
    [
        'import pytest\npytest.importorskip("a_package_that_is_not_installed")\n\ndef test_a():\n    assert True\n',
        "import pytest\n\n@pytest.mark.skip(reason='later')\ndef test_a():\n    assert True\n",
    ],
    ids=["module-level importorskip", "skipped test"],
)
def test_a_skip_fails_the_run(pytester: pytest.Pytester, module: str) -> None:
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(test_skipping=module, test_passing="def test_b():\n    assert True\n")
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider", "-p", "no:xdist")
    assert result.ret == 1
    result.stdout.fnmatch_lines(["*unexpected skips*test_skipping*"])


def test_no_skip_passes(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(test_passing="def test_b():\n    assert True\n")
    assert pytester.runpytest_inprocess("-p", "no:cacheprovider", "-p", "no:xdist").ret == 0
