"""Mutation testing of the numba kernels with cosmic-ray (``make mutation-kernels``), and the survivors no one
explained.

    python scripts/mutation_kernels.py [--config cosmic-ray.toml] [--equivalent tests/mutation_equivalent_kernels.txt]
                                       [--workers N] [--retest-survivors] [--report-only]

mutmut (``make mutation``) cannot mutate a numba kernel: it skips decorated functions, and numba cannot compile the
wrapper it puts around an undecorated one. cosmic-ray writes each mutant into the source file itself and runs the
test command, so numba compiles the mutant. Since it edits the file in place, this script runs it in a copy of the
tree (``mutants/kernels`` for ``cosmic-ray.toml``, ``mutants/<config's name>`` for another configuration), never in
the working tree, and removes numba's cache of the mutated module before each test run (a stale cache would test the
previous mutant). With ``--workers N`` the mutants run N at a time, each worker (cosmic-ray's ``http-worker``) in a
copy of its own under the session's folder, since each writes its mutant into its copy's file.

``--retest-survivors`` runs the survivors of the last session again with the working tree's tests (written for
them since), copied into the session's folders; the mutated module must be the one the session was made from.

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
import sqlite3
import subprocess
import sys
import time
import tomllib
from collections import Counter, defaultdict
from pathlib import Path

from mutation_report import listed  # the same list format, this script's folder being on sys.path

ROOT = Path(__file__).resolve().parents[1]
COPIED = ("src", "tests", "configs", "pyproject.toml")


def _tool(name: str) -> str:
    return str(Path(sys.executable).parent / name)


def _work_dir(config: Path) -> Path:
    """The session's folder: ``mutants/kernels`` for the default configuration, else named after the config."""
    return ROOT / "mutants" / ("kernels" if config.name == "cosmic-ray.toml" else config.stem)


def _copy_tree(config: Path, work: Path) -> None:
    """A fresh copy of what the tests need, without caches (numba's would belong to the working tree's files)."""
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", ".hypothesis", "mutants")
    for name in COPIED:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, work / name, ignore=ignore)
        else:
            shutil.copy2(src, work / name)
    shutil.copy2(config, work / "cosmic-ray.toml")


def _worker_dirs(work: Path, workers: int) -> list[Path]:
    return [work / f"worker-{i}" for i in range(workers)] if workers > 1 else []


def _session_config(config: Path, work: Path, ports: list[int]) -> Path:
    """The config with a test command that first drops numba's cache of the mutated modules, and the workers' URLs
    (cosmic-ray's http distributor) when there are several."""
    cfg = tomllib.loads(config.read_text(encoding="utf-8"))["cosmic-ray"]
    paths = [cfg["module-path"]] if isinstance(cfg["module-path"], str) else list(cfg["module-path"])
    caches = " ".join(f"{Path(p).parent}/__pycache__/{Path(p).stem}.*.nb[ci]" for p in paths)
    command = f"sh -c 'rm -f {caches}; exec {cfg['test-command']}'"
    text = config.read_text(encoding="utf-8").replace(json.dumps(cfg["test-command"]), json.dumps(command))
    if command not in text:
        raise SystemExit(f"{config}: write test-command on one line, in double quotes")
    if ports:
        local = '[cosmic-ray.distributor]\nname = "local"\n'
        if local not in text:
            raise SystemExit(f'{config}: name the distributor as [cosmic-ray.distributor] name = "local"')
        urls = ", ".join(f'"http://localhost:{port}"' for port in ports)
        http = f'[cosmic-ray.distributor]\nname = "http"\n\n[cosmic-ray.distributor.http]\nworker-urls = [{urls}]\n'
        text = text.replace(local, http)
    out = work / "session.toml"
    out.write_text(text, encoding="utf-8")
    return out


def _env(tree: Path) -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(tree / "src"), PATH=f"{Path(sys.executable).parent}:{os.environ['PATH']}")


def _run(args: list[str], work: Path) -> None:
    subprocess.run(args, cwd=work, env=_env(work), check=True)


def _retest_survivors(session: Path, work: Path, workers: int) -> int:
    """Refresh the session's copies of the tests from the working tree and forget the survivors' results, so that
    ``cosmic-ray exec`` runs them again; returns how many. Refuses if a mutated module changed since the session."""
    cfg = tomllib.loads((work / "cosmic-ray.toml").read_text(encoding="utf-8"))["cosmic-ray"]
    paths = [cfg["module-path"]] if isinstance(cfg["module-path"], str) else list(cfg["module-path"])
    for path in paths:
        if (ROOT / path).read_bytes() != (work / path).read_bytes():
            raise SystemExit(f"{path} changed since the session was made: its mutants are not these; start anew")
    for tree in [work, *_worker_dirs(work, workers)]:
        if tree.exists():
            shutil.rmtree(tree / "tests")
            shutil.copytree(ROOT / "tests", tree / "tests", ignore=shutil.ignore_patterns("__pycache__"))
    with sqlite3.connect(session) as db:
        n = db.execute("DELETE FROM work_results WHERE lower(test_outcome) = 'survived'").rowcount
    return int(n)


def _exec(session: Path, work: Path, workers: int, first_port: int) -> None:
    """``cosmic-ray exec``: in the session's folder, or through ``workers`` http workers in copies of their own."""
    dirs = _worker_dirs(work, workers)
    procs = []
    try:
        for i, tree in enumerate(dirs):
            if not tree.exists():
                tree.mkdir()
                for name in (*COPIED, "cosmic-ray.toml"):
                    src = work / name
                    (shutil.copytree if src.is_dir() else shutil.copy2)(src, tree / name)
            log = (tree / "worker.log").open("a", encoding="utf-8")
            command = [_tool("cosmic-ray"), "http-worker", "--port", str(first_port + i)]
            procs.append(subprocess.Popen(command, cwd=tree, env=_env(tree), stdout=log, stderr=subprocess.STDOUT))
        if procs:
            time.sleep(3.0)  # the workers' servers up before the first request
        _run([_tool("cosmic-ray"), "exec", str(work / "session.toml"), str(session)], work)
    finally:
        for proc in procs:
            proc.terminate()
            proc.wait()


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
    parser.add_argument("--workers", type=int, default=1, help="mutants run at a time (default 1)")
    parser.add_argument("--port", type=int, default=9876, help="the first worker's port, with --workers > 1")
    parser.add_argument("--retest-survivors", action="store_true",
                        help="run the last session's survivors again with the working tree's tests")  # fmt: skip
    parser.add_argument("--report-only", action="store_true", help="the report of the last session, nothing run")
    args = parser.parse_args()
    if args.workers < 1:
        parser.error(f"--workers must be at least 1; got {args.workers}")
    work = _work_dir(args.config)
    session = work / "session.sqlite"
    ports = [args.port + i for i in range(args.workers)] if args.workers > 1 else []
    if not args.report_only:
        if not session.exists():
            _copy_tree(args.config, work)
            config = _session_config(args.config, work, [])
            _run([_tool("cosmic-ray"), "baseline", str(config)], work)
            _run([_tool("cosmic-ray"), "init", str(config), str(session)], work)
            _run([_tool("cr-filter-operators"), str(session), str(config)], work)
        elif args.retest_survivors:
            print(f"{_retest_survivors(session, work, args.workers)} survivors to run again", file=sys.stderr)
        _session_config(args.config, work, ports)
        _exec(session, work, args.workers, args.port)
    if not session.exists():
        raise SystemExit(f"no session in {work}: run scripts/mutation_kernels.py --config {args.config} first")
    return report(session, args.equivalent)


if __name__ == "__main__":
    sys.exit(main())
