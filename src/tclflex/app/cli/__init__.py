"""The command line: ``tclflex evaluate``, ``run``, ``baseline``, ``forecast``, ``oracle``, ``reproduce``, ``data``,
``cache``, ``scale``, ``tcl``.

Every error on bad input is one line on stderr and exit code 2; nothing is written when one occurs.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from tclflex.app.cli import data, evaluate, forecast, paper, run, scale, tcl
from tclflex.core.errors import ConfigError, TclflexError
from tclflex.core.io import check_output_dir, check_output_file
from tclflex.core.processes import Interrupted, install_signal_handlers

__all__ = ["build_parser", "configure_logging", "console_main", "main"]


#: An example for each command's ``--help`` (its prog without ``tclflex``).
EXAMPLES: dict[str, str] = {
    "evaluate": "tclflex evaluate --zone all --policy rbc --protocol test-split",
    "oracle": "tclflex oracle --zone 1 --hours 0:336 --out results/oracle",
    "run": "tclflex run --config mpc_district --zone 1 --seeds 1 --out results/mpc",
    "baseline": "tclflex baseline ppo --zone 1 --seeds 1 --hours 0:336",
    "forecast train": "tclflex forecast train --out weights --max-minutes 10",
    "forecast ensemble": "tclflex forecast ensemble weights/a weights/b --out weights/ensemble",
    "forecast evaluate": "tclflex forecast evaluate --json",
    "forecast boost": "tclflex forecast boost --out weights/boosted --max-minutes 5",
    "reproduce": "tclflex reproduce --quick --out results/reproduce-quick",
    "data synth": "tclflex data synth --buildings 10000 --seed 0 --out districts/n10k",
    "data check": "tclflex data check my_district",
    "data import-citylearn": "tclflex data import-citylearn citylearn_dataset/schema.json --out my_district",
    "cache info": "tclflex cache info",
    "cache clear": "tclflex cache clear",
    "scale": "tclflex scale --district districts/n10k --backend processes --shards 2 --hours 4344:4512",
    "tcl track": "tclflex tcl track --n 10000 --hours 24 --signal regd --seed 0 --json",
    "tcl district": "tclflex tcl district --zone 1 --hours 4800:4968 --aggregator filter --devices 100",
}


class _HelpFormatter(argparse.HelpFormatter):
    """Every option's default in its help, unless the help says it already (or there is none to show); the
    example of the epilog kept on its own line."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if text.startswith("example:"):
            return "\n".join(indent + line for line in text.splitlines())
        return super()._fill_text(text, width, indent)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        nothing = any(action.default is x for x in (None, False, argparse.SUPPRESS))
        shown = "default" in text or not action.option_strings or nothing
        return text if shown else f"{text} (default: %(default)s)"


def _add_verbosity(parser: argparse.ArgumentParser) -> None:
    """-v / -q on every command that does work (given after the command's name); every parser's help shows the
    options' defaults."""
    parser.formatter_class = _HelpFormatter
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not actions:
        group = parser.add_mutually_exclusive_group()
        group.add_argument("-v", "--verbose", action="count", default=0, help="more messages (debug)")
        group.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
        return
    for sub in actions:
        for child in sub.choices.values():
            example = EXAMPLES.get(child.prog.removeprefix("tclflex").strip())
            if example is not None and child.epilog is None:
                child.epilog = f"example:\n  {example}"
            _add_verbosity(child)


def build_parser() -> argparse.ArgumentParser:
    from tclflex import __version__

    parser = argparse.ArgumentParser(prog="tclflex", description=__doc__)
    parser.add_argument("--version", action="version", version=f"tclflex {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for commands in (evaluate, run, forecast, paper, data, scale, tcl):
        commands.add_parsers(sub)
    _add_verbosity(parser)
    return parser


class _Formatter(logging.Formatter):
    """Progress and notes as plain lines; warnings and errors say so."""

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        return text if record.levelno <= logging.INFO else f"tclflex: {record.levelname.lower()}: {text}"


def configure_logging(verbosity: int) -> None:
    """tclflex's messages to standard error: -1 (``-q``) warnings only, 0 progress, 1 (``-v``) and more debug."""
    logger = logging.getLogger("tclflex")
    for handler in list(logger.handlers):
        logger.removeHandler(handler)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter())
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING if verbosity < 0 else logging.INFO if verbosity == 0 else logging.DEBUG)


def _check_outputs(args: argparse.Namespace) -> None:
    """Every output path of the command usable before any work (``--out`` a folder, ``--trace-out`` a file), and
    never inside the installed package's data or weights."""
    package = Path(__file__).resolve().parents[2]
    for name, check in (("out", check_output_dir), ("trace_out", check_output_file)):
        value = getattr(args, name, None)
        if value:
            path = Path(value)
            option = "--" + name.replace("_", "-")
            if path.resolve().is_relative_to(package):
                raise ConfigError(f"{option} {path}: inside the installed package ({package}); choose another folder")
            check(path, option)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(-1 if getattr(args, "quiet", False) else getattr(args, "verbose", 0))
    handles_signals = threading.current_thread() is threading.main_thread()
    if handles_signals:
        install_signal_handlers()
    try:
        _check_outputs(args)
        code: int = args.func(args)
    except TclflexError as exc:
        print(f"tclflex: error: {exc}", file=sys.stderr)
        return 2
    except (Interrupted, KeyboardInterrupt) as exc:
        signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
        name = signal.Signals(signum).name
        hint = "; what finished is on disk (--resume finishes the rest)" if hasattr(args, "resume") else ""
        print(f"tclflex: interrupted ({name}){hint}", file=sys.stderr)
        return 128 + signum
    finally:
        if handles_signals:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            signal.signal(signal.SIGINT, signal.default_int_handler)
    return code


if __name__ == "__main__":
    sys.exit(main())


def console_main() -> None:
    """Entry point of the ``tclflex`` console script."""
    sys.exit(main())
