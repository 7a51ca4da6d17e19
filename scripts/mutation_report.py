"""The mutation scores per module after ``mutmut run`` (``make mutation``), and the survivors nobody explained.

    python scripts/mutation_report.py [--equivalent tests/mutation_equivalent.txt] [--results FILE] [--module M]

Reads ``mutmut results --all true`` (or saved copies of its output, ``--results``: several are merged, the
mutants of the last one each with its latest verdict; a function that changed between them must have been run
again in full) and the list of surviving mutants known to be equivalent or harmless (one per line: the mutant's
name, then the reason; ``#`` starts a comment). Prints a Markdown table per module: mutants, killed (a timeout
counts: the tests did not pass), listed as equivalent, surviving and unexplained, untested (no test covers the
function), not run (a run of some mutants only: ``mutmut run NAME*``), and the score killed / (mutants -
equivalent - not run); ``--module`` keeps the modules whose name starts so. Exits with 1 while a survivor is
neither killed nor listed or a mutant was not run, and names listed mutants that are no longer survivors (their
entry is stale: the code moved, or a test now kills them).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTANT = re.compile(r"^\s*(\S+__mutmut_\d+): (.+?)\s*$")


def module_of(name: str) -> str:
    """tclflex.core.cost.x_raw_costs__mutmut_3 -> tclflex.core.cost (methods are x\u01c1Class\u01c1method)."""
    return re.split(r"\.x[_\u01c1]", name, maxsplit=1)[0]


def listed(path: Path) -> dict[str, str]:
    entries: dict[str, str] = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        text = line.split("#", 1)[0].strip()
        if text:
            name, _, reason = text.partition(" ")
            if not reason.strip():
                raise SystemExit(f"{path}: {name} has no reason")
            entries[name] = reason.strip()
    return entries


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--equivalent", type=Path, default=ROOT / "tests" / "mutation_equivalent.txt")
    parser.add_argument("--results", type=Path, action="append", default=[],
                        help="a saved `mutmut results --all true` listing; several: a later run's verdicts replace "
                        "an earlier one's, where it checked the mutant")  # fmt: skip
    parser.add_argument("--module", action="append", default=[], help="only the modules whose name starts so")
    args = parser.parse_args()
    listings = [path.read_text(encoding="utf-8") for path in args.results] or [
        subprocess.run([Path(sys.executable).parent / "mutmut", "results", "--all", "true"], cwd=ROOT,
                       capture_output=True, text=True, check=True).stdout
    ]  # fmt: skip
    runs = [{m.group(1): m.group(2) for m in filter(None, map(MUTANT.match, out.splitlines()))} for out in listings]
    status = {}  # the mutants of the last listing (the code as it is), each with its latest verdict
    for name in runs[-1]:
        verdicts = [run[name] for run in runs if run.get(name, "not checked") != "not checked"]
        status[name] = verdicts[-1] if verdicts else "not checked"
    if args.module:
        status = {k: v for k, v in status.items() if module_of(k).startswith(tuple(args.module))}
    if not status:
        raise SystemExit("no mutants: run `mutmut run` (make mutation) first")
    equivalent = listed(args.equivalent)
    counts: dict[str, Counter[str]] = defaultdict(Counter)
    unexplained = []
    for name, state in status.items():
        c = counts[module_of(name)]
        c["mutants"] += 1
        if state in ("killed", "timeout"):
            c["killed"] += 1
        elif state == "not checked":
            c["not run"] += 1
        elif name in equivalent:
            c["equivalent"] += 1
        elif state == "no tests":
            c["untested"] += 1
            unexplained.append((name, state))
        else:
            c["unexplained"] += 1
            unexplained.append((name, state))
    print("| module | mutants | killed | equivalent (listed) | surviving, unexplained | untested | not run | score |")
    print("|---|---|---|---|---|---|---|---|")
    for module, c in sorted(counts.items()):
        scored = c["mutants"] - c["equivalent"] - c["not run"]
        print(f"| `{module}` | {c['mutants']} | {c['killed']} | {c['equivalent']} | {c['unexplained']} | "
              f"{c['untested']} | {c['not run']} | {100 * c['killed'] / max(scored, 1):.1f} % |")  # fmt: skip
    modules = {module_of(n) for n in status}
    stale = sorted(n for n in equivalent if status.get(n) in ("killed", "timeout")
                   or (n not in status and module_of(n) in modules))  # fmt: skip
    for name in stale:
        print(f"stale entry in {args.equivalent.name}: {name} is {status.get(name, 'not a mutant')}", file=sys.stderr)
    for name, state in sorted(unexplained):
        print(f"unexplained: {name}: {state} (mutmut show {name})", file=sys.stderr)
    not_run = sum(c["not run"] for c in counts.values())
    if not_run:
        print(f"{not_run} mutants not run: the figures are of a partial run", file=sys.stderr)
    return 1 if unexplained or not_run else 0


if __name__ == "__main__":
    sys.exit(main())
