"""``touchloc bench index``: prints :func:`touchloc.bench.index.bench`'s table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from touchloc.cli._common import write_text

HELP = "the search index's cold build and first query per robot, in fresh processes"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", action="append", default=None,
                        help="robot (repeatable; as bench mesh takes them) (default: the "
                             "shipped robots and kuka)")
    parser.add_argument("--surface", action="append", choices=("collision", "visual"),
                        default=None, help="repeatable (default: both)")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--write-prebuilt", action="store_true",
                        help="first write the shipped robots' hygiene masks into "
                             "touchloc/meshes/prebuilt (a maintainer's step)")


def run(args: argparse.Namespace) -> int:
    from touchloc.bench import index
    from touchloc.bench.mesh import robot_path
    from touchloc.meshes import ROBOTS

    robots = args.robot or [*ROBOTS, "kuka"]
    for r in robots:
        robot_path(r)  # an unknown robot: one line, exit 2
    if args.write_prebuilt:
        files = index.write_prebuilt()
        print(f"wrote {len(files)} prebuilt hygiene masks into {files[0].parent}")
    print("touchloc bench index: a Localizer (hierarchical, defaults) built in a fresh process "
          "with an empty cache (cold), then again with the cache full (warm); first and second "
          "localize of the warm process")
    head = (f"{'robot':16s} {'surface':9s} {'faces':>7s} {'cold s':>7s} {'warm s':>7s} "
            f"{'first ms':>9s} {'second ms':>9s} {'prebuilt':>8s}")
    print(head)
    print("-" * len(head), flush=True)
    rows = []
    for r in robots:
        for s in args.surface or ("collision", "visual"):
            row = index.bench(r, s)
            rows.append(row)
            print(f"{r:16s} {s:9s} {row['faces']:7d} {row['cold_s']:7.2f} {row['warm_s']:7.2f} "
                  f"{row['first_ms']:9.1f} {row['second_ms']:9.1f} "
                  f"{'yes' if row['prebuilt'] else 'no':>8s}", flush=True)
    if args.json is not None:
        write_text(args.json, json.dumps(rows, indent=1))
        print(f"wrote {args.json}")
    return 0
