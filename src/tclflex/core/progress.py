"""Progress bars: one library (tqdm) for every long piece of work, on standard error.

A bar shows only on a terminal and never under ``-q`` (the ``tclflex`` logger above INFO); while it shows, the
package's log lines are printed above it rather than through it. Where no bar shows, the work logs its own
milestones (``logging``), so a run in a pipe or a CI log still says how far it got.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from typing import Any


@contextlib.contextmanager
def progress_bar(total: int | None, unit: str, desc: str) -> Iterator[Any]:
    """A tqdm bar of ``total`` ``unit`` s named ``desc`` (see the module docstring); call ``update(n)`` on it."""
    from tqdm import tqdm
    from tqdm.contrib.logging import logging_redirect_tqdm

    quiet = not logging.getLogger("tclflex").isEnabledFor(logging.INFO)  # -q: no bar either
    with tqdm(total=total, unit=unit, desc=desc, disable=True if quiet else None, leave=False) as bar:
        if bar.disable:
            yield bar
        else:
            with logging_redirect_tqdm(loggers=[logging.getLogger("tclflex")]):
                yield bar
