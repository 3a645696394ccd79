"""``touchloc compare``: runs :func:`touchloc.training.compare.compare`, prints its markdown
table and writes it as markdown, CSV, JSON and a bar plot; ``touchloc compare SWEEP_DIR``
tabulates a ``touchloc sweep`` directory instead (:func:`touchloc.training.sweep.table`) and
draws its learning curves (:func:`touchloc.training.sweep.plot_curves`)."""

from __future__ import annotations

import argparse

from touchloc.cli._common import (
    BASELINES,
    LOCALIZATIONS,
    UsageError,
    check_env_id,
    env_help,
    positive_int,
)

HELP = "compare baselines and policies under every localization mode, or a sweep's trials"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sweep", nargs="?", default=None, metavar="SWEEP_DIR",
                        help="a touchloc sweep directory: print its trials grouped by config "
                             "(and write SWEEP_DIR/compare.md, .json) instead of running agents")
    parser.add_argument("--env", default=None, help=env_help() + " (required without SWEEP_DIR)")
    parser.add_argument("--episodes", type=positive_int, default=20,
                        help="episodes per row (each row runs the same seeds); the default "
                             "takes minutes, the training README's tables use 100 (about half "
                             "an hour)")
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed + i")
    parser.add_argument(
        "--policy", action="append", default=None,
        help="policy (run dir, model.zip or shipped name); repeatable; default: the env's "
             "shipped ones",
    )
    parser.add_argument("--baselines", default=None,
                        help="comma list (default: all of " + ", ".join(BASELINES) + ")")
    parser.add_argument("--localizations", default=",".join(LOCALIZATIONS),
                        help="comma list of localization modes")
    parser.add_argument("--out", default="compare", help="output directory")
    parser.add_argument(
        "--curves", nargs="+", default=None, metavar="RUN_DIR",
        help="also plot these training runs' eval curves into curves-<Env>.png",
    )
    parser.add_argument("--difficulty", default=None,
                        help="v1 ids: nominal (default) or hard")
    parser.add_argument("--heldout", type=positive_int, default=None, metavar="N",
                        help="with SWEEP_DIR: also evaluate every trial's final model on N "
                             "held-out episodes (the same for all; kept in each run directory)")
    parser.add_argument("--heldout-seed", type=int, default=100_000,
                        help="the held-out episodes' first seed")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    if args.sweep is not None:
        names = [] if args.baselines is None else [b for b in args.baselines.split(",") if b]
        bad = [b for b in names if b not in BASELINES]
        if bad:
            raise UsageError(f"unknown baseline(s) {bad}; baselines are {', '.join(BASELINES)}")
        return _sweep(Path(args.sweep), args.heldout, args.heldout_seed, names,
                      not args.no_progress)
    if args.heldout is not None:
        raise UsageError("--heldout evaluates a sweep's runs: give SWEEP_DIR")
    if args.env is None:
        raise UsageError("give --env ID (or a sweep directory)")
    check_env_id(args.env)
    baselines = None if args.baselines is None else [b for b in args.baselines.split(",") if b]
    locs = [loc for loc in args.localizations.split(",") if loc]
    bad = [loc for loc in locs if loc not in LOCALIZATIONS]
    if bad or not locs:
        raise UsageError(f"unknown localization(s) {bad}; choose from {', '.join(LOCALIZATIONS)}")
    from touchloc.training import compare as cmp
    from touchloc.training.config import env_short_name

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    level = "" if args.difficulty is None else f"-{args.difficulty}"
    stem = out / f"compare-{env_short_name(args.env)}{level}"
    rows = cmp.compare(args.env, args.episodes, args.seed, baselines, args.policy, locs,
                       progress=not args.no_progress, cache=stem.with_suffix(".cache.json"),
                       difficulty=args.difficulty)
    md = cmp.markdown(rows, args.env, args.episodes, args.seed)
    stem.with_suffix(".md").write_text(md)
    stem.with_suffix(".csv").write_text(cmp.to_csv(rows))
    stem.with_suffix(".json").write_text(cmp.to_json(rows))
    cmp.plot(rows, args.env, stem.with_suffix(".png"))
    if args.curves:
        cmp.plot_curves(args.curves, out / f"curves-{env_short_name(args.env)}.png")
    print(md)
    print(f"wrote {stem}.md, .csv, .json, .png")
    return 0


def _sweep(path, heldout: int | None, seed: int, baselines: list[str], progress: bool) -> int:
    import json

    from touchloc.training import sweep

    try:
        summary = sweep.load_summary(path)
    except FileNotFoundError as e:
        raise UsageError(str(e)) from None
    md = sweep.markdown(summary)
    out = path if path.is_dir() else path.parent
    references = {}
    if baselines and heldout is None:
        raise UsageError("--baselines with SWEEP_DIR runs them on the held-out episodes: "
                         "give --heldout N")
    if heldout is not None:
        rows = sweep.heldout(summary, heldout, seed, progress=progress)
        try:
            extra = sweep.heldout_baselines(summary, baselines, heldout, seed, out,
                                            progress=progress)
        except ValueError as e:
            raise UsageError(str(e)) from None
        references = {f"{r['config']['baseline']} (held out)": r["pooled_success"]
                      for r in extra}
        rows += extra
        md += "\n" + sweep.heldout_markdown(summary, rows, heldout, seed)
        (out / "heldout.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "compare.md").write_text(md)
    (out / "compare.json").write_text(json.dumps(sweep.table(summary), indent=2) + "\n")
    sweep.plot_curves(summary, out / "curves.png", references=references)
    print(md)
    print(f"wrote {out / 'compare.md'}, {out / 'compare.json'}, {out / 'curves.png'}")
    return 0
