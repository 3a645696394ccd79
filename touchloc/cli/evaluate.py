"""``touchloc evaluate``: prints :func:`touchloc.training.evaluate.evaluate`'s metrics as a
table and writes them as JSON."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from touchloc.cli._common import (
    BASELINES,
    LOCALIZATIONS,
    UsageError,
    check_env_id,
    env_help,
    positive_int,
    write_text,
)

HELP = "evaluate a policy or baseline on an env"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, help=env_help())
    who = parser.add_mutually_exclusive_group(required=True)
    who.add_argument("--baseline", choices=BASELINES, help="a scripted baseline")
    who.add_argument("--policy", default=None,
                     help="a trained SB3 policy: run dir, model.zip, shipped name or env id "
                          "(its shipped policy), or an rl_zoo3 log directory")
    parser.add_argument("--episodes", type=positive_int, default=200,
                        help="episodes; episode i is reset(seed=seed + i)")
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed + i")
    parser.add_argument("--localization", choices=LOCALIZATIONS, default=None,
                        help="override the env's localization (default: what the baseline "
                             "is meant for, or what the policy was trained with)")
    parser.add_argument("--json", type=Path, default=None,
                        help="write every metric and the per-episode outcomes here as JSON")
    parser.add_argument("--difficulty", default=None,
                        help="v1 ids: nominal (default) or hard")
    parser.add_argument("--fusion", action="store_true",
                        help="localization estimate: the observation holds the fused estimate "
                             "of the current contact (the env's fusion=True)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    check_env_id(args.env)
    from touchloc.training.evaluate import baseline_factory, evaluate

    kw = {} if args.difficulty is None else {"difficulty": args.difficulty}
    if args.fusion:
        kw["fusion"] = True

    if args.policy is not None:
        from touchloc.training.policy import load_policy

        policy = load_policy(args.policy)
        # default: the sensing the policy was trained with
        loc = args.localization or policy.env_kwargs.get("localization", "estimate")
        _check_fusion(args, loc)
        res = evaluate(args.env, policy, args.episodes, args.seed,
                       progress=not args.no_progress, name=policy.name, localization=loc,
                       **kw)
    else:
        from touchloc.training.baselines import BASELINES as KNOWN

        loc = args.localization or KNOWN[args.baseline].localization
        _check_fusion(args, loc)
        res = evaluate(args.env, baseline_factory(args.baseline), args.episodes, args.seed,
                       progress=not args.no_progress, name=args.baseline, localization=loc,
                       **kw)
    print(summary(res))
    if args.json is not None:
        write_text(args.json, json.dumps(res, indent=2) + "\n")
        print(f"wrote {args.json}")
    else:
        print("(--json PATH writes every metric and the per-episode outcomes)")
    return 0


def _check_fusion(args: argparse.Namespace, localization: str) -> None:
    if args.fusion and localization != "estimate":
        raise UsageError(f"--fusion fuses the localizer's estimates: it needs localization "
                         f"estimate, not {localization}")


def _pct(x: float | None) -> str:
    return "    -  " if x is None else f"{100 * x:5.1f} %"


def _ci(ci: list[float] | None) -> str:
    return "" if ci is None else f" [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _num(x: float | None, unit: str, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f} {unit}"


def summary(res: dict) -> str:
    """The metrics of one evaluation as a small table (rates with their 95 % Wilson interval;
    "-": the env does not report it, or no episode to take it over)."""
    n = res["episodes"]
    loc = res.get("env_kwargs", {}).get("localization", "default")
    if res.get("env_kwargs", {}).get("fusion"):
        loc += ", fused"
    wins = res["outcomes"].count("success")

    def rate(label: str, key: str, extra: str = "") -> str:
        return f"  {label:28s} {_pct(res.get(key))}{_ci(res.get(key + '_ci95'))}{extra}"

    lines = [
        f"{res['env']}: {res['policy']} (localization {loc}), {n} episodes from seed "
        f"{res['seed']}, {res['steps']} steps in {res['wall_s']:.1f} s; 95 % Wilson interval "
        "in brackets",
        rate("success rate", "success_rate", f"  ({wins} of {n})"),
        rate("clean success rate", "clean_success_rate", "  (no re-contact)"),
        rate("damage rate", "damage_rate"),
        rate("separation rate", "separation_rate", "  median time to separation "
             f"{_num(res.get('time_to_separation_median'), 's')}"),
        rate("2 cm clearance rate", "clear_rate", "  median time to 2 cm "
             f"{_num(res.get('time_to_clear_median'), 's')}"),
        rate("re-contact rate", "recontact_rate"),
        f"  {'peak force (median)':28s} {_num(res.get('peak_force_median'), 'N', 1)}",
        f"  {'impact peak force (median)':28s} {_num(res.get('impact_peak_force_median'), 'N', 1)}",
        f"  {'force at detection (median)':28s} "
        f"{_num(res.get('force_at_detection_median'), 'N', 1)}",
        f"  {'detection delay (median)':28s} "
        f"{_num(res.get('detection_delay_ms_median'), 'ms', 1)}",
        "  success by touched link (the first link the obstacle touched):",
    ]
    for link, r in res["success_by_touched_link"].items():
        ci = res["success_by_touched_link_ci95"][link]
        lines.append(f"    {link:26s} {_pct(r)}{_ci(ci)}  "
                     f"({res['episodes_by_touched_link'][link]} episodes)")
    return "\n".join(lines)
