"""``touchloc bench train``: prints :func:`touchloc.bench.train.run`'s table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from touchloc.cli._common import (
    UsageError,
    check_env_id,
    config_choice,
    env_help,
    nonnegative_int,
    override,
    positive_int,
    write_text,
)

HELP = "training steps per second with 1 env and with one per core, in the same run"


def _counts(text: str) -> tuple[int, ...]:
    try:
        counts = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated counts, got {text!r}") from None
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"counts must be at least 1, got {text!r}")
    return counts


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="touchloc/PlanarArmRecovery-v0", help=env_help())
    parser.add_argument("--algo", default="ppo", help="ppo or sac")
    parser.add_argument("--config", default=None,
                        help="YAML config (default: the shipped one for env and algo); 'none' "
                             "for SB3's defaults")
    parser.add_argument("--set", dest="overrides", metavar="KEY=VALUE", type=override,
                        action="append", default=[], help="override one config key; repeatable")
    parser.add_argument("--n-envs", type=_counts, default=None,
                        help="comma list of env counts (default: 1 and one per core)")
    parser.add_argument("--timesteps", type=positive_int, default=4096,
                        help="env steps per row (rounded up to whole rollouts)")
    parser.add_argument("--repeats", type=positive_int, default=1,
                        help="rows per count, in alternation (1, N, 1, N, ...)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-freq", type=nonnegative_int, default=0,
                        help="evaluate every this many env steps, as training does (0: never)")
    parser.add_argument("--eval-episodes", type=positive_int, default=20,
                        help="episodes per evaluation")
    parser.add_argument("--reset-ahead", choices=("on", "off", "both"), default="off",
                        help="rows with more than one env: workers that reset ahead, SB3's "
                             "plain SubprocVecEnv, or both in alternation")
    parser.add_argument("--json", type=Path, default=None, help="write the rows here as JSON")


def run(args: argparse.Namespace) -> int:
    if args.env.startswith("touchloc/"):
        check_env_id(args.env)
    if args.algo.lower() not in ("ppo", "sac"):
        raise UsageError(f"unknown algo {args.algo!r}; choose ppo or sac")
    from touchloc.bench import train as bt

    config = config_choice(args.config)
    head = (f"{'n_envs':>6s} {'ahead':>5s} {'steps':>7s} {'learn s':>8s} {'steps/s':>8s} "
            f"{'rollout s':>9s} {'update s':>8s} {'main cpu s':>10s} {'workers cpu s':>13s} "
            f"{'load':>5s}")
    print(f"touchloc bench train: {args.env} {args.algo.upper()}, {args.timesteps} steps per "
          f"row, seed {args.seed}"
          + (f", {args.eval_episodes} evaluation episodes every {args.eval_freq} steps"
             if args.eval_freq else "") + "; speedup over the mean of the 1-env rows")
    print(head)
    print("-" * len(head), flush=True)

    def show(r: dict) -> None:
        ahead = "yes" if r["reset_ahead"] else ("no" if r["n_envs"] > 1 else "-")
        print(f"{r['n_envs']:6d} {ahead:>5s} {r['timesteps']:7d} {r['learn_s']:8.1f} "
              f"{r['steps_per_s']:8.1f} {r['rollout_s']:9.1f} {r['update_s']:8.1f} "
              f"{r['main_cpu_s']:10.1f} "
              f"{r['workers_cpu_s']:13.1f} {r['load']:5.2f}", flush=True)

    res = bt.run(args.env, args.n_envs, args.timesteps, args.repeats, args.seed, args.algo,
                 config, dict(args.overrides), on_row=show, eval_freq=args.eval_freq,
                 eval_episodes=args.eval_episodes,
                 reset_ahead={"on": (True,), "off": (False,), "both": (True, False)}[
                     args.reset_ahead])
    for n, v in res["steps_per_s"].items():
        ratio = res["speedup"][n]
        label = n.replace("-ahead", " env(s), resetting ahead") if "-ahead" in n else \
            f"{n} env(s)"
        print(f"  {label}: {v:.1f} steps/s mean" +
              ("" if ratio is None else f", {ratio:.2f}x the 1-env rows"))
    print("rollout s: collecting rollouts (envs, forward pass, evaluations); update s: the "
          "gradient updates; "
          "main/workers cpu s: CPU time of the trainer / the env processes in learn; load: "
          "1-min load average before the row (the machine's other users)")
    if args.json:
        write_text(args.json, json.dumps(res, indent=1))
        print(f"wrote {args.json}")
    return 0
