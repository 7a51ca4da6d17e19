"""``python -m tclflex``: the ``tclflex`` command."""

from __future__ import annotations

from tclflex.app.cli import console_main

if __name__ == "__main__":
    console_main()
