"""Mutation testing of the numba kernels with cosmic-ray (``make mutation-kernels``), and the survivors no one
explained.

    python scripts/mutation_kernels.py [--config cosmic-ray.toml] [--equivalent tests/mutation_equivalent_kernels.txt]
                                       [--report-only]

mutmut (``make mutation``) cannot mutate a numba kernel: it skips decorated functions, and numba cannot compile the
wrapper it puts around an undecorated one. cosmic-ray writes each mutant into the source file itself and runs the
test command, so numba compiles the mutant. Since it edits the file in place, this script runs it in a copy of the
tree (``mutants/kernels``), never in the working tree, and removes numba's cache of the mutated module before each
test run (a stale cache would test the previous mutant).

Steps: copy the tree, ``cosmic-ray baseline`` (the tests pass on the copy unmutated), ``cosmic-ray init``,
``cr-filter-operators`` (the config's excluded operators), ``cosmic-ray exec`` (resumes a session left
unfinished: only the mutants without a result run), then the report. The report is a Markdown table per
module (mutants, killed, listed as equivalent, surviving and unexplained, score killed / (mutants -
equivalent)); each survivor is named ``module:definition:operator:occurrence`` with its diff. Exit 1 while a
survivor is not in the list of equivalent mutants (one per line: the name, then the reason; ``#`` starts a
comment) or a mutant has no result.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tomllib
from collections import Counter, defaultdict
from pathlib import Path

from mutation_report import listed  # the same list format, this script's folder being on sys.path

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / "mutants" / "kernels"
COPIED = ("src", "tests", "configs", "pyproject.toml")


def _tool(name: str) -> str:
    return str(Path(sys.executable).parent / name)


def _copy_tree(config: Path) -> None:
    """A fresh copy of what the tests need, without caches (numba's would belong to the working tree's files)."""
    if WORK.exists():
        shutil.rmtree(WORK)
    WORK.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", ".hypothesis")
    for name in COPIED:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, WORK / name, ignore=ignore)
        else:
            shutil.copy2(src, WORK / name)
    shutil.copy2(config, WORK / "cosmic-ray.toml")


def _session_config(config: Path) -> Path:
    """The config with a test command that first drops numba's cache of the mutated modules."""
    cfg = tomllib.loads(config.read_text(encoding="utf-8"))["cosmic-ray"]
    paths = [cfg["module-path"]] if isinstance(cfg["module-path"], str) else list(cfg["module-path"])
    caches = " ".join(f"{Path(p).parent}/__pycache__/{Path(p).stem}.*.nb[ci]" for p in paths)
    command = f"sh -c 'rm -f {caches}; exec {cfg['test-command']}'"
    text = config.read_text(encoding="utf-8").replace(json.dumps(cfg["test-command"]), json.dumps(command))
    if command not in text:
        raise SystemExit(f"{config}: write test-command on one line, in double quotes")
    out = WORK / "session.toml"
    out.write_text(text, encoding="utf-8")
    return out


def _run(args: list[str]) -> None:
    env = dict(os.environ, PYTHONPATH=str(WORK / "src"), PATH=f"{Path(sys.executable).parent}:{os.environ['PATH']}")
    subprocess.run(args, cwd=WORK, env=env, check=True)


def report(session: Path, equivalent_path: Path) -> int:
    dump = subprocess.run([_tool("cosmic-ray"), "dump", str(session)], capture_output=True, text=True, check=True)
    equivalent = listed(equivalent_path) if equivalent_path.exists() else {}
    counts: dict[str, Counter[str]] = defaultdict(Counter)
    unexplained, names = [], set()
    for line in dump.stdout.splitlines():
        item, result = json.loads(line)
        m = item["mutations"][0]
        module = m["module_path"].removeprefix("src/").removesuffix(".py").replace("/", ".")
        name = f"{module}:{m['definition_name']}:{m['operator_name']}:{m['occurrence']}"
        c = counts[module]
        if result is None:
            c["not run"] += 1
            continue
        if result["worker_outcome"] == "skipped":  # filtered out (an excluded operator)
            continue
        names.add(name)
        c["mutants"] += 1
        if result["test_outcome"] in ("killed", "incompetent"):
            c["killed"] += 1
        elif name in equivalent:
            c["equivalent"] += 1
        else:
            c["unexplained"] += 1
            unexplained.append((name, result.get("diff") or ""))
    print("| module | mutants | killed | equivalent (listed) | surviving, unexplained | not run | score |")
    print("|---|---|---|---|---|---|---|")
    for module, c in sorted(counts.items()):
        scored = c["mutants"] - c["equivalent"]
        print(f"| `{module}` | {c['mutants']} | {c['killed']} | {c['equivalent']} | {c['unexplained']} | "
              f"{c['not run']} | {100 * c['killed'] / max(scored, 1):.1f} % |")  # fmt: skip
    for name in sorted(set(equivalent) - names):
        print(f"stale entry in {equivalent_path.name}: {name} is killed or no longer a mutant", file=sys.stderr)
    for name, diff in sorted(unexplained):
        print(f"unexplained: {name}\n{diff}", file=sys.stderr)
    not_run = sum(c["not run"] for c in counts.values())
    if not_run:
        print(f"{not_run} mutants not run: the figures are of a partial run", file=sys.stderr)
    return 1 if unexplained or not_run else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", type=Path, default=ROOT / "cosmic-ray.toml")
    parser.add_argument("--equivalent", type=Path, default=ROOT / "tests" / "mutation_equivalent_kernels.txt")
    parser.add_argument("--report-only", action="store_true", help="the report of the last session, nothing run")
    args = parser.parse_args()
    session = WORK / "session.sqlite"
    if not args.report_only:
        if not session.exists():
            _copy_tree(args.config)
            config = _session_config(args.config)
            _run([_tool("cosmic-ray"), "baseline", str(config)])
            _run([_tool("cosmic-ray"), "init", str(config), str(session)])
            _run([_tool("cr-filter-operators"), str(session), str(config)])
        _run([_tool("cosmic-ray"), "exec", str(WORK / "session.toml"), str(session)])
    if not session.exists():
        raise SystemExit("no session: run `make mutation-kernels` first")
    return report(session, args.equivalent)


if __name__ == "__main__":
    sys.exit(main())
