"""``touchloc sweep``: runs :func:`touchloc.training.sweep.run_sweep` (Ray Tune; the ``sweep``
extra) and prints the sweep's table."""

from __future__ import annotations

import argparse

from touchloc.cli._common import (
    UsageError,
    check_env_id,
    config_choice,
    env_help,
    positive_int,
    value,
)

HELP = "train every config x seed as a Ray Tune trial, locally or on a Ray cluster (sweep extra)"


def _seeds(text: str) -> list[int]:
    try:
        if "," in text:
            return [int(t) for t in text.split(",") if t.strip()]
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a seed count (3: seeds 0,1,2) or a comma list (0,1,2), got {text!r}"
        ) from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"the seed count must be at least 1, got {n}")
    return list(range(n))


def _swept(text: str) -> tuple[str, list]:
    key, sep, values = text.partition("=")
    if not sep or not key.strip() or not values.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=V1,V2,..., got {text!r}")
    return key.strip(), [value(v) for v in values.split(",")]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, help=env_help())
    parser.add_argument("--algo", default="ppo", help="ppo or sac")
    parser.add_argument("--seeds", type=_seeds, required=True,
                        help="a count (3: seeds 0, 1, 2) or a comma list of seeds (0,5,9)")
    parser.add_argument("--set", dest="sets", metavar="KEY=V1,V2", type=_swept,
                        action="append", default=[],
                        help="sweep one config key over these values (YAML each), e.g. --set "
                             "learning_rate=1e-4,3e-4; localization=none,estimate sweeps the "
                             "env's sensing; repeatable: the grid of every combination")
    parser.add_argument("--timesteps", type=positive_int, required=True,
                        help="env steps per trial (rounded up to whole rollouts)")
    parser.add_argument("--out", required=True,
                        help="sweep directory: runs/<one run directory per trial>, "
                             "summary.json, ray/ (Ray Tune's records)")
    parser.add_argument("--address", default=None,
                        help="a running Ray cluster's address (ray start --head prints it; "
                             "'auto': the local one); default: start a local Ray")
    parser.add_argument("--config", default=None,
                        help="YAML config (default: the shipped one for env and algo); 'none' "
                             "for SB3's defaults")
    parser.add_argument("--n-envs", type=positive_int, default=1,
                        help="envs (and CPUs) per trial")
    parser.add_argument("--cpus", type=positive_int, default=None,
                        help="CPUs of the local Ray (default: all); ignored with --address")
    parser.add_argument("--eval-episodes", type=positive_int, default=20,
                        help="episodes of each run's final evaluation")
    parser.add_argument("--eval-freq", type=positive_int, default=None,
                        help="env steps between evaluations, for learning curves "
                             "(default: one evaluation, at the end)")
    parser.add_argument("--imitation", action="store_true",
                        help="use the config's imitation section (default: PPO from scratch)")


def run(args: argparse.Namespace) -> int:
    import sys

    if args.env.startswith("touchloc/"):
        check_env_id(args.env)
    sets = dict(args.sets)
    if len(sets) != len(args.sets):
        raise UsageError("a key is swept twice; give all its values in one --set")
    from touchloc.training import sweep

    config = config_choice(args.config)
    summary = sweep.run_sweep(
        args.env, args.algo, args.seeds, sets, args.timesteps, args.out, address=args.address,
        config=config, n_envs=args.n_envs, num_cpus=args.cpus,
        eval_episodes=args.eval_episodes, eval_freq=args.eval_freq,
        imitation=None if args.imitation else False,
        log=lambda m: print(m, file=sys.stderr, flush=True))
    print(sweep.markdown(summary))
    failed = [t for t in summary["trials"] if t["status"] != "ok"]
    for t in failed:
        print(f"trial {t['config']} seed {t['seed']} failed: {t['error']}", file=sys.stderr)
    print(f"{len(summary['trials'])} trials in {summary['wall_s']:.1f} s; wrote "
          f"{args.out}/summary.json (touchloc compare {args.out} reads it)")
    return 1 if failed else 0
