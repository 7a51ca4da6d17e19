"""``python -m tclflex.app.cli``: the ``tclflex`` command."""

from __future__ import annotations

from tclflex.app.cli import console_main

console_main()
