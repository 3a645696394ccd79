"""The ``touchloc`` command line.

Each subcommand lives in the module that owns its concept; this file only maps names to
modules and imports the one module whose command runs, so ``touchloc --help`` stays fast and
the core never imports PyBullet or torch by accident. A command module provides
``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# (group, name) -> (module, help). group None is a top-level command.
COMMANDS: dict[tuple[str | None, str], tuple[str, str]] = {
    ("bench", "paper"): (
        "touchloc.localize.bench_paper",
        "Ralph & Pai §4: planar-arm feature identification and localization under noise",
    ),
    ("bench", "mesh"): (
        "touchloc.localize.bench_mesh",
        "contact localization on mesh arms: accuracy, latency and scaling per strategy",
    ),
    ("bench", "sim"): (
        "touchloc.envs.bench_sim",
        "physics rate, exact contact torques and the momentum observer",
    ),
    ("bench", "e2e"): (
        "touchloc.envs.e2e",
        "simulated collisions localized from the observer's τ̂, per touched link",
    ),
    ("bench", "env"): ("touchloc.envs.bench_env", "environment steps per second per id"),
    (None, "demo"): ("touchloc.envs.demo", "one collision: detect, localize, recover, picture"),
    (None, "evaluate"): ("touchloc.training.evaluate", "evaluate a policy or baseline on an env"),
    (None, "train"): ("touchloc.training.train", "train a recovery policy with stable-baselines3"),
    (None, "compare"): ("touchloc.training.compare", "compare baselines and policies"),
}


def _selected(argv: list[str]) -> tuple[str | None, str] | None:
    """The (group, name) that argv names, if any: only that module gets imported."""
    words = [a for a in argv if not a.startswith("-")][:2]
    if words and (None, words[0]) in COMMANDS:
        return None, words[0]
    if len(words) == 2 and (words[0], words[1]) in COMMANDS:
        return words[0], words[1]
    return None


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="touchloc",
        description="Feel where a robot arm was hit from its joint torques, and recover.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    groups: dict[str, argparse._SubParsersAction] = {}
    chosen = _selected(argv)
    for key, (module, help_) in COMMANDS.items():
        group, name = key
        if group is None:
            p = sub.add_parser(name, help=help_, description=help_)
        else:
            if group not in groups:
                g = sub.add_parser(group, help=f"{group} commands: " + ", ".join(
                    n for (gg, n) in COMMANDS if gg == group))
                groups[group] = g.add_subparsers(dest="subcommand", metavar="NAME")
            p = groups[group].add_parser(name, help=help_, description=help_)
        p.set_defaults(_module=module)
        if key == chosen:
            _load(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    module = getattr(args, "_module", None)
    if module is None:
        parser.print_help()
        return 2
    return int(_load(module).run(args) or 0)


def _load(module: str):
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name and (e.name == module or module.startswith(e.name + ".")):
            raise SystemExit(f"touchloc: command module {module} is missing") from e
        heavy = e.name in ("torch", "stable_baselines3")
        extra = " (pip install 'touchloc[train]')" if heavy else ""
        raise SystemExit(f"touchloc: this command needs the package {e.name!r}{extra}") from e


if __name__ == "__main__":
    sys.exit(main())
