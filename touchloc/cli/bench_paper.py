"""``touchloc bench paper``: prints :func:`touchloc.bench.paper.run`'s tables."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from touchloc.cli._common import positive_int, write_text

HELP = "Ralph & Pai §4: planar-arm feature identification and localization under noise"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trials", type=positive_int, default=20000, help="trials per noise level")
    p.add_argument("--seed", type=int, default=0, help="noise level i uses seed + i")
    p.add_argument("--noise", type=float, nargs="+", default=None,
                   help="relative noise levels ||τ_d − τ_ideal|| / ||τ_d|| (default: the "
                        "paper's, 0.01 0.02 0.05 0.10 0.15 0.20 0.25 0.30)")
    p.add_argument("--json", type=Path, default=None, help="write the results as JSON here")
    p.add_argument("--plot", type=Path, default=Path("out/bench_paper_cdf.png"),
                   help="PNG of the cumulative localization-error distribution (Fig. 2)")


def _fmt(x) -> str:
    return "    -" if x is None else f"{x:5.2f}" if x < 10 else f"{x:5.1f}"


def run(args: argparse.Namespace) -> int:
    from touchloc.bench import paper

    print(f"touchloc bench paper: planar arm, {args.trials} trials per level, seed {args.seed}")
    noise = paper.NOISE_LEVELS if args.noise is None else args.noise
    res = paper.run(args.trials, noise, args.seed, plot=args.plot)
    paper_mis = dict(zip(paper.NOISE_LEVELS, paper.PAPER["misclassification_pct"]))
    paper_w5 = dict(zip(paper.NOISE_LEVELS, paper.PAPER["within5_pct"]))
    print()
    print("                 misclassification %              within 5 % of L (correct only) %")
    print(" noise    paper  ours:paper  ours:constrained    paper  ours:paper  ours:constrained")
    for lvl, r in zip(res.noise, res.rows):
        pm, pw = paper_mis.get(lvl), paper_w5.get(lvl)
        print(
            f" {lvl:5.2f}    {_fmt(pm)}       {_fmt(r['paper']['misclassification_pct'])}"
            f"             {_fmt(r['constrained']['misclassification_pct'])}    {_fmt(pw)}"
            f"       {_fmt(r['paper']['within5_pct'])}             "
            f"{_fmt(r['constrained']['within5_pct'])}"
        )
    print()
    print(" within 5 % of the true position (|d_est − d| ≤ 0.05 d), the paper's other reading:")
    print(" noise  " + "  ".join(f"{m:>12s}" for m in paper.MODES))
    for lvl, r in zip(res.noise, res.rows):
        print(f" {lvl:5.2f}  "
              + "  ".join(f"{r[m]['within5_of_true_pct']:12.1f}" for m in paper.MODES))
    print()
    print(" where the misclassifications are (% of misclassified trials / % of all trials):")
    print(" noise   within 0.1 L of a joint: paper  constrained   no admissible hypothesis: paper")
    for lvl, r in zip(res.noise, res.rows):
        print(f" {lvl:5.2f}                         "
              f"{r['paper']['misclassified_near_joint_pct']:5.1f}"
              f"        {r['constrained']['misclassified_near_joint_pct']:5.1f}"
              f"                              {r['paper']['no_admissible_pct']:5.2f}")
    print(f"\nplot: {args.plot}")
    if args.json:
        write_text(args.json, json.dumps(res.as_dict(), indent=2))
        print(f"json: {args.json}")
    return 0
