"""``touchloc bench sim``: prints :func:`touchloc.bench.sim.run`'s table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from touchloc.cli._common import positive_int, write_text

HELP = "physics rate, exact contact torques and the momentum observer"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="panda", help="shipped robot name or URDF path")
    parser.add_argument("--steps", type=positive_int, default=3000,
                        help="steps per rate measurement")
    parser.add_argument("--fa-steps", type=positive_int, default=10_000,
                        help="free steps for false alarms")
    parser.add_argument("--preset", default="panda", help="torque sensor preset (ideal, panda)")
    parser.add_argument("--gain", type=float, default=None,
                        help="observer K_O, 1/s (default: the observer's own)")
    parser.add_argument("--false-alarm-rate", type=float, default=1e-6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="write the results here")


def run(args: argparse.Namespace) -> int:
    from touchloc.bench import sim
    from touchloc.envs.observer import DEFAULT_GAIN

    gain = DEFAULT_GAIN if args.gain is None else args.gain
    print(f"touchloc bench sim: robot={args.robot} seed={args.seed} preset={args.preset} "
          f"K_O={gain}/s false_alarm_rate={args.false_alarm_rate}", flush=True)
    res = sim.run(args.robot, args.steps, args.fa_steps, args.preset, gain,
                  args.false_alarm_rate, args.seed)
    print("seeds: " + " ".join(f"{k}={v}" for k, v in res.seeds.items()))
    width = max(len(r[0]) for r in res.rows)
    print()
    for name, value in res.rows:
        print(f"{name:<{width}}  {value:>10}")
    if args.json is not None:
        write_text(args.json, json.dumps(res.values, indent=2) + "\n")
        print(f"\nwrote {args.json}")
    return 0
