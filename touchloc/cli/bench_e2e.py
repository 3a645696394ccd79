"""``touchloc bench e2e``: prints :func:`touchloc.bench.e2e.run`'s table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from touchloc.cli._common import UsageError, nonnegative_int, positive_int, write_text

HELP = ("simulated collisions localized at detection from the sensed τ̂ and fused over the "
        "rest of the contact, per touched link, and false alarms in free motion")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="curved",
                   help="shipped robot name, robot.yaml or URDF path (default curved)")
    p.add_argument("--links", nargs="+", default=None,
                   help="links to drive into obstacles (default: the robot.yaml's "
                        "bench.e2e_links; curved: link5 link6 link7)")
    p.add_argument("--trials", type=positive_int, default=20, help="trials per link")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sensor", "--preset", dest="sensor", default="panda",
                   help="sensor preset of touchloc/meshes/sensors.yaml: ideal | v0 | panda | harsh")
    p.add_argument("--free-steps", type=nonnegative_int, default=10_000,
                   help="physics steps of free motion (no obstacle) counted for false alarms")
    p.add_argument("--surface", default="visual", choices=("visual", "collision"),
                   help="localization surface")
    p.add_argument("--strategy", default=None, help="localizer strategy (default: its own)")
    p.add_argument("--fuse-steps", type=nonnegative_int, default=200,
                   help="after the detection the press goes on: fuse (loc.update after "
                        "loc.reset()) each control step's reading while the detector fires "
                        "and the arm touches the sphere, at most this many (1 ms steps; 0: "
                        "no fusion), and score the last fused estimate against the contact "
                        "at the last step it fuses (where it poses its answer)")
    p.add_argument("--json", type=Path, default=None, help="write per-link results as JSON here")


def run(args: argparse.Namespace) -> int:
    from touchloc.meshes import sensor_presets

    presets = sensor_presets()
    if args.sensor not in presets:
        raise UsageError(f"unknown sensor preset {args.sensor!r}; presets are {sorted(presets)}")
    from touchloc.bench import e2e

    print(f"touchloc bench e2e: {args.robot}, {args.surface} surface, sensor {args.sensor}, "
          f"{args.trials} trials per link, seed {args.seed}", flush=True)
    links = None if args.links is None else tuple(args.links)
    res = e2e.run(args.robot, links, args.trials, args.seed, args.sensor, args.surface,
                  args.strategy, free_steps=args.free_steps, fuse_steps=args.fuse_steps)
    print("\n localized at detection")
    print(f" {'touched link':14s} {'trials':>6s} {'right link %':>12s} {'median err mm':>13s}"
          f" {'p90 err mm':>10s} {'detected %':>10s} {'in region %':>11s}")
    for link, r in res["links"].items():
        if link == "multi-link":
            print(f" {link:14s} {r['trials']:6.0f}   (several links touched: not a single contact)")
            continue
        if link == "no-contact":
            print(f" {link:14s} {r['trials']:6.0f}   (the press never touched the sphere)")
            continue
        print(f" {link:14s} {r['trials']:6.0f} {r['right_link_pct']:12.1f} "
              f"{r['err_mm_median']:13.1f} {r['err_mm_p90']:10.1f} {r['detected_pct']:10.1f}"
              f" {r['in_region_pct']:11.1f}")
    if args.fuse_steps > 0:
        print("\n fused over the contact (loc.update from the detection on, while the detector "
              f"fires and the arm touches, at most {args.fuse_steps} steps), at its end")
        print(f" {'touched link':14s} {'trials':>6s} {'right link %':>12s} "
              f"{'median err mm':>13s} {'p90 err mm':>10s} {'samples':>7s} {'steps':>6s}")
        for link, r in res["links"].items():
            if "fused_right_link_pct" not in r:
                continue
            print(f" {link:14s} {r['trials']:6.0f} {r['fused_right_link_pct']:12.1f} "
                  f"{r['fused_err_mm_median']:13.1f} {r['fused_err_mm_p90']:10.1f} "
                  f"{r['fused_samples_median']:7.0f} {r['fused_steps_median']:6.0f}")
    print(f"\n detection delay (median): {res['detection_delay_ms_median']:.1f} ms; "
          f"alarms before contact: {res['early_alarm_pct']:.1f} % of trials")
    print(f" false alarms in free motion: {res['false_alarms_per_10k_steps']:.2f} per 10k steps "
          f"({res['free_motion_steps']} steps)")
    sigma = ", ".join(f"{x:.3f}" for x in res["noise_std"])
    print(f" noise_std the detector assumes (N·m per joint): {sigma}")
    if args.json:
        keys = ("robot", "sensor", "seed", "trials", "fuse_steps", "links",
                "false_alarms_per_10k_steps",
                "free_motion_steps", "detection_delay_ms_median", "early_alarm_pct",
                "noise_std")
        write_text(args.json, json.dumps({k: res[k] for k in keys}, indent=2))
    return 0
