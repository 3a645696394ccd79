"""``touchloc train``: runs :func:`touchloc.training.train.train` and prints where the run is
and how it went."""

from __future__ import annotations

import argparse

from touchloc.cli._common import (
    LOCALIZATIONS,
    config_choice,
    env_help,
    nonnegative_int,
    override,
    positive_int,
)

HELP = "train a recovery policy with stable-baselines3 (needs the train extra)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, help=env_help())
    parser.add_argument("--algo", default="ppo", help="ppo or sac")
    parser.add_argument("--config", default=None,
                        help="YAML config (default: training/configs/<Env>-<algo>.yaml if "
                             "shipped, else SB3's defaults); 'none' for SB3's defaults")
    parser.add_argument("--timesteps", type=positive_int, default=None,
                        help="override the config's n_timesteps; rounded up to whole rollouts "
                             "(PPO: n_steps × n_envs), which is what SB3 runs, and said so")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None,
                        help="run directory (default runs/<Env>-<algo>[-<localization>]-s<seed>)")
    parser.add_argument("--n-envs", type=positive_int, default=None,
                        help="envs stepped in parallel, one process each (1: in this "
                             "process); default: the config's n_envs, else one per core")
    parser.add_argument("--reset-ahead", action="store_true",
                        help="with n_envs > 1: two env instances per worker, one reset while "
                             "the other plays (default: SB3's SubprocVecEnv, one instance "
                             "reset in the step that ends its episode; no gain measured yet)")
    parser.add_argument("--localization", choices=LOCALIZATIONS, default=None,
                        help="what the policy observes of the contact (default: the env's)")
    parser.add_argument("--set", dest="overrides", metavar="KEY=VALUE", type=override,
                        action="append", default=[],
                        help="override one config key (YAML value), e.g. --set "
                             "learning_rate=1e-4; repeatable")
    parser.add_argument("--eval-freq", type=positive_int, default=10_000,
                        help="env steps between evals")
    parser.add_argument("--eval-episodes", type=positive_int, default=20)
    parser.add_argument("--checkpoint-freq", type=nonnegative_int, default=50_000,
                        help="env steps between checkpoints; 0 disables")
    parser.add_argument("--threads", type=positive_int, default=1, help="torch threads")
    parser.add_argument("--max-minutes", type=float, default=None,
                        help="stop after this much wall time and save the run as usual")
    parser.add_argument("--tensorboard", action=argparse.BooleanOptionalAction, default=None,
                        help="log to <run>/tb (default: if tensorboard is installed)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--imitation-teacher", metavar="NAME", default=None,
                       help="behaviour-clone this scripted baseline before PPO (replaces the "
                            "config's imitation teacher; the section's other keys or defaults)")
    group.add_argument("--no-imitation", action="store_true",
                       help="ignore the config's imitation section: PPO from scratch")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("-v", "--verbose", type=int, default=0, help="SB3's verbosity")


def run(args: argparse.Namespace) -> int:
    import json

    from touchloc.training.train import train

    run_dir = train(
        args.env,
        args.algo,
        config=config_choice(args.config),
        timesteps=args.timesteps,
        seed=args.seed,
        out=args.out,
        n_envs=args.n_envs,
        localization=args.localization,
        overrides=dict(args.overrides),
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq,
        threads=args.threads,
        max_minutes=args.max_minutes,
        tensorboard=args.tensorboard,
        progress=not args.no_progress,
        verbose=args.verbose,
        imitation=False if args.no_imitation else args.imitation_teacher,
        reset_ahead=args.reset_ahead,
    )
    metrics = json.loads((run_dir / "metrics.json").read_text())
    summary = {k: metrics.get(k) for k in ("timesteps", "wall_time_s", "steps_per_s")}
    if "imitation" in metrics:
        im = metrics["imitation"]
        summary["total_wall_time_s"] = metrics.get("total_wall_time_s")
        for key in ("teacher_success_rate", "bc_loss", "student_success_rate"):
            summary[f"imitation_{key}"] = im.get(key)
    for key in ("final_eval_mean_reward", "final_eval_success_rate"):
        if key in metrics:
            summary[key] = metrics[key]
    print(f"run directory: {run_dir}")
    width = max(len(k) for k in summary)
    for key, value in summary.items():
        print(f"  {key:<{width}}  {value}")
    return 0
