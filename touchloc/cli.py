"""The ``touchloc`` command line.

Each subcommand lives in the module that owns its concept; this file only maps
names to ``module:function`` and imports a module when its command runs, so
``touchloc --help`` stays fast and the core never imports PyBullet or torch.
A command module provides ``add_arguments(parser)`` and ``run(args) -> int``.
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
    ("bench", "env"): ("touchloc.envs.bench_env", "environment steps per second per id"),
    (None, "demo"): ("touchloc.envs.demo", "one collision: detect, localize, recover, picture"),
    (None, "evaluate"): ("touchloc.training.evaluate", "evaluate a policy or baseline on an env"),
    (None, "train"): ("touchloc.training.train", "train a recovery policy with stable-baselines3"),
    (None, "compare"): ("touchloc.training.compare", "compare baselines and policies"),
}


def _available(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="touchloc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    groups: dict[str, argparse._SubParsersAction] = {}
    for (group, name), (module, help_) in COMMANDS.items():
        try:
            present = _available(module)
        except ModuleNotFoundError:
            present = False
        if not present:
            continue
        if group is None:
            p = sub.add_parser(name, help=help_, description=help_)
        else:
            if group not in groups:
                g = sub.add_parser(group, help=f"{group} commands")
                groups[group] = g.add_subparsers(dest="subcommand", metavar="NAME")
            p = groups[group].add_parser(name, help=help_, description=help_)
        p.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    module = getattr(args, "_module", None)
    if module is None:
        parser.print_help()
        return 2
    return int(importlib.import_module(module).run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
