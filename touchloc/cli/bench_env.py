"""``touchloc bench env``: prints :func:`touchloc.bench.env.run`'s table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from touchloc.cli._common import ENV_IDS, LOCALIZATIONS, check_env_id, positive_int, write_text

HELP = "environment steps per second per id"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", action="append", default=None,
                        help="id to bench (repeatable; default all: " + ", ".join(ENV_IDS) + ")")
    parser.add_argument("--localization", action="append", choices=LOCALIZATIONS, default=None,
                        help="repeatable; default all")
    parser.add_argument("--steps", type=positive_int, default=1000, help="env steps per row")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None,
                        help="write {env id: {localization: steps/s, physics_share: "
                             "{localization: share}}} here")


def run(args: argparse.Namespace) -> int:
    for env_id in args.env or ():
        check_env_id(env_id)
    from touchloc.bench import env

    print(f"touchloc bench env: {args.steps} steps per row, seed {args.seed}, "
          f"policy retreat_localized, one process")
    head = (f"{'env':32s} {'localization':>12s} {'steps/s':>9s} {'cpu steps/s':>11s} "
            f"{'with resets':>11s} {'ms/step':>8s} {'episodes':>8s} {'detected':>8s} "
            f"{'physics':>8s}")
    print(head)
    print("-" * len(head), flush=True)
    rows = []
    for env_id in args.env or env.ENV_IDS:  # row by row, so each prints when measured
        for mode in args.localization or env.MODES:
            r = env.bench(env_id, mode, args.steps, args.seed)
            rows.append({"env": env_id, "localization": mode, **r})
            print(f"{env_id:32s} {mode:>12s} {r['steps_per_s']:9.0f} "
                  f"{r['cpu_steps_per_s']:11.0f} {r['with_resets']:11.0f} "
                  f"{r['ms_per_step']:8.2f} {r['episodes']:8d} {r['detected_frac']:8.1%} "
                  f"{r['physics_share']:8.1%}", flush=True)
    print("physics: the share of step time inside PyBullet's stepSimulation")
    if args.json:
        write_text(args.json, json.dumps(env.to_json(rows), indent=1))
        print(f"wrote {args.json}")
    return 0
