"""``touchloc bench e2e``: prints :func:`touchloc.bench.e2e.run`'s table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from touchloc.cli._common import positive_int, write_text

HELP = "simulated collisions localized from the observer's τ̂, per touched link"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="curved", help="shipped robot name or URDF path")
    p.add_argument("--links", nargs="+", default=["link5", "link6", "link7"],
                   help="links to drive into obstacles")
    p.add_argument("--trials", type=positive_int, default=20, help="trials per link")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", default="panda", help="sensor preset: ideal | panda")
    p.add_argument("--surface", default="visual", choices=("visual", "collision"),
                   help="localization surface")
    p.add_argument("--strategy", default=None, help="localizer strategy (default: its own)")
    p.add_argument("--json", type=Path, default=None, help="write per-link results as JSON here")


def run(args: argparse.Namespace) -> int:
    from touchloc.bench import e2e

    print(f"touchloc bench e2e: {args.robot}, {args.surface} surface, sensor {args.preset}, "
          f"{args.trials} trials per link, seed {args.seed}", flush=True)
    res = e2e.run(args.robot, tuple(args.links), args.trials, args.seed, args.preset,
                  args.surface, args.strategy)
    print(f"\n {'touched link':14s} {'trials':>6s} {'right link %':>12s} {'within 2 cm %':>13s}"
          f" {'median err mm':>13s} {'detected %':>10s} {'in region %':>11s}")
    for link, r in res["links"].items():
        if link == "multi-link":
            print(f" {link:14s} {r['trials']:6.0f}   (several links touched: not a single contact)")
            continue
        print(f" {link:14s} {r['trials']:6.0f} {r['correct_link_pct']:12.1f} "
              f"{r['within_tol_pct']:13.1f} {r['err_mm_median']:13.1f} {r['detected_pct']:10.1f}"
              f" {r['in_region_pct']:11.1f}")
    if args.json:
        write_text(args.json, json.dumps({"robot": res["robot"], "seed": res["seed"],
                                          "links": res["links"]}, indent=2))
    return 0
