"""``tclflex data synth|check|import-citylearn`` and ``tclflex cache info|clear``: district folders and the
forecast cache."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from tclflex.app.cli.common import log
from tclflex.core.errors import ConfigError, DataError


def _cmd_data_synth(args: argparse.Namespace) -> int:
    from tclflex.scale import synth

    try:
        zones = tuple(int(z) for z in args.zones.split(","))
    except ValueError:
        raise ConfigError(f"--zones must be a comma-separated list of zones, got {args.zones!r}") from None
    if args.export_csv and args.buildings > 200:
        raise ConfigError("--export-csv is for small districts (at most 200 buildings)")

    from tclflex.core.progress import progress_bar

    with progress_bar(8760, "h", "sizing devices") as bar:
        shown = [0]

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - shown[0])
            shown[0] = done
            if done == total or done % (24 * 30 * 3) < 24 * 7:
                log.info(f"sizing devices: hour {done}/{total}")

        district = synth.generate(args.buildings, args.seed, zones, progress=progress)
    out = synth.save(district, args.out)
    print(f"wrote {out / synth.SPEC_FILE} and {out / synth.META_FILE}: {json.dumps(district.summary())}")
    if args.export_csv:
        for folder in synth.export_csv(district, args.export_csv):
            print(f"wrote {folder} (the --data DIR layout)")
    return 0


def _cmd_data_check(args: argparse.Namespace) -> int:
    from tclflex.data.check import check_folder

    report = check_folder(args.folder)
    if args.json:
        print(json.dumps({"folder": str(report.folder), "ok": report.ok, "buildings": report.n_buildings,
                          "hours": report.n_hours, "problems": report.problems, "notes": report.notes}))  # fmt: skip
        return 0 if report.ok else 2
    for note in report.notes:
        log.info(f"note: {note}")
    for problem in report.problems:
        print(f"tclflex: problem: {problem}", file=sys.stderr)
    if not report.ok:
        raise DataError(
            f"{report.folder}: {len(report.problems)} problem(s); nothing can run on it until they are fixed"
        )
    print(f"{report.folder}: {report.n_buildings} buildings, {report.n_hours} hours: ready for --data")
    return 0


def _cmd_data_import(args: argparse.Namespace) -> int:
    from tclflex.data import load_folder
    from tclflex.data.citylearn import import_citylearn

    report = import_citylearn(args.schema, args.out, drop_unmodelled=args.drop_unmodelled)
    for note in report.notes:
        log.info(f"note: {note}")
    for what in report.dropped:
        log.warning(f"left out (--drop-unmodelled): {what}")
    data = load_folder(report.out)  # the folder loads as any --data DIR
    print(
        f"wrote {report.out}: {data.n_buildings} buildings, {data.n_hours} hours"
        + (f"; left out: {len(report.dropped)} unmodelled part(s), listed in import.json" if report.dropped else "")
    )
    return 0


def _cmd_cache(args: argparse.Namespace) -> int:
    from tclflex.core.cache import cache_info, clear_cache

    if args.cache_command == "clear":
        removed = clear_cache()
        print(f"removed {removed / 2**20:.1f} MB from {cache_info().root}")
        return 0
    info = cache_info()
    if args.json:
        print(json.dumps({"root": str(info.root), "entries": info.n_entries, "bytes": info.n_bytes,
                          "limit_bytes": info.limit_bytes,
                          "kinds": {k: {"entries": n, "bytes": b} for k, (n, b) in info.kinds.items()}}))  # fmt: skip
        return 0
    print(f"{info.root}: {info.n_entries} entries, {info.n_bytes / 2**20:.1f} MB of at most "
          f"{info.limit_bytes / 2**20:.0f} MB (TCLFLEX_CACHE_MAX_MB)")  # fmt: skip
    for kind, (n, size) in sorted(info.kinds.items()):
        print(f"  {kind}: {n} entries, {size / 2**20:.1f} MB")
    return 0


def add_parsers(sub: Any) -> None:
    """The parsers of this module\'s subcommands."""
    data = sub.add_parser(
        "data", help="district folders: check one, import a CityLearn dataset, make a synthetic district"
    )
    data_sub = data.add_subparsers(dest="data_command", required=True)
    sy = data_sub.add_parser(
        "synth",
        help="a synthetic district of N buildings made from the 36 real ones, reproducible from a seed",
        description="Draw N buildings from the bundled zones' 36 (scaled, shifted and perturbed loads, varied tanks "
        "and PV), size their devices on the year and store them compactly (the base series once plus a few numbers "
        "per building) in --out, for tclflex scale.",
    )
    sy.add_argument("--buildings", type=int, required=True, help="N, the number of buildings")
    sy.add_argument("--seed", type=int, default=0, help="default 0")
    sy.add_argument("--zones", default="1,2,3,4", help="the base buildings' zones (default 1,2,3,4)")
    sy.add_argument("--out", metavar="DIR", required=True, help="where to write district.npz and district.json")
    sy.add_argument("--export-csv", metavar="DIR",
                    help="also write the --data DIR layout, one folder per zone (small N only)")  # fmt: skip
    sy.set_defaults(func=_cmd_data_synth)

    im = data_sub.add_parser(
        "import-citylearn",
        help="convert a CityLearn 2.x dataset (schema.json and its CSV files) into the --data DIR layout",
        description="Read a CityLearn 2.x schema.json and the building and weather files it names (by column "
        "position, as CityLearn does) and write a --data DIR folder: heat pumps, electric heaters, chilled- and "
        "hot-water tanks (autosized ones keep their safety factor as the capacity in hours of peak demand) and PV. "
        "What tclflex does not model (batteries, heating, EVs, indoor-temperature dynamics, power outages) stops "
        "the import, or is left out with --drop-unmodelled and listed in OUT/import.json.",
    )
    im.add_argument("schema", metavar="SCHEMA.json", help="the dataset's schema.json (or its folder)")
    im.add_argument("--out", metavar="DIR", required=True, help="a new or empty folder")
    im.add_argument(
        "--drop-unmodelled",
        action="store_true",
        help="leave out what tclflex does not model instead of stopping (recorded in import.json)",
    )
    im.set_defaults(func=_cmd_data_import)

    ck = data_sub.add_parser(
        "check",
        help="check a district folder (the --data DIR layout) and list every problem, before a long run",
        description="Read every file of a --data DIR folder and report each problem on its own line (missing files "
        "or columns, cells that are not numbers, negative energies, calendars that disagree, files of other lengths, "
        "values whose size says the unit is wrong); exit code 0 when the folder is ready, 2 otherwise.",
    )
    ck.add_argument("folder", metavar="DIR", help="the district folder")
    ck.add_argument("--json", action="store_true", help="problems and notes as one JSON object")
    ck.set_defaults(func=_cmd_data_check)

    ca = sub.add_parser(
        "cache",
        help="the cache of computed forecasts: where it is, its size, clear it",
        description="The learned forecasts of each district are computed once and kept in the user cache folder "
        "(TCLFLEX_CACHE_DIR overrides it), keyed by the weights' and the data's fingerprint, at most "
        "TCLFLEX_CACHE_MAX_MB megabytes (default 1024; the least recently used entries go first).",
    )
    ca_sub = ca.add_subparsers(dest="cache_command", required=True)
    info = ca_sub.add_parser("info", help="the cache's folder, entries and size")
    info.add_argument("--json", action="store_true", help="as one JSON object")
    info.set_defaults(func=_cmd_cache)
    clear = ca_sub.add_parser("clear", help="delete every cached entry")
    clear.set_defaults(func=_cmd_cache)
