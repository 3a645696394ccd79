"""``touchloc evaluate``: run a policy or baseline for N seeded episodes, print and save metrics.

Episode ``i`` is ``reset(seed=seed + i)``: the scenario is a function of that seed alone, so
every policy and baseline meets the same obstacles. Metrics (ground truth from the simulator):

- ``success_rate``: episodes ending in success (goal reached, out of contact, no damage);
- ``peak_force_median``: N, median over episodes of the peak contact force after detection
  (while the policy is in control);
- ``time_to_separation_median``: s from the first detection to the first step out of contact,
  median over the episodes that separated (``null`` if none did); ``separation_rate`` says how
  many;
- ``time_to_clear_median``: s from the first detection until the true clearance first
  reaches 2 cm (``CLEAR_DISTANCE``), over the episodes that got there: the impact bounces the
  link off within one step, so separation alone does not tell a retreat from a bounce;
- ``recontact_rate``: episodes with a contact after having separated.

``evaluate(env_id, policy, episodes, seed, **env_kwargs)`` takes anything with ``reset(info)``
and ``act(obs)``, or a callable ``robot_info -> policy``; a ``--policy PATH`` for SB3 models
only has to build such an object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import touchloc.envs  # noqa: F401  (registers the ids)
from touchloc.envs import ENV_IDS


def _median(x: list[float]) -> float | None:
    x = [v for v in x if np.isfinite(v) and v >= 0.0]  # -1: never separated
    return float(np.median(x)) if x else None


def evaluate(
    env_id: str,
    policy: Any,
    episodes: int,
    seed: int = 0,
    progress: bool = True,
    name: str | None = None,
    **env_kwargs: Any,
) -> dict[str, Any]:
    """Metrics of ``policy`` over ``episodes`` episodes of ``env_id`` (see module docstring).

    ``policy`` has ``reset(info=None)`` and ``act(obs) -> action``, or is a callable taking
    the env's ``RobotInfo`` and returning one.
    """
    if env_id not in gym.registry:
        raise ValueError(f"unknown env id {env_id!r}; ids are {list(ENV_IDS)}")
    if int(episodes) < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    env = gym.make(env_id, **env_kwargs)
    try:
        if not hasattr(policy, "act"):
            policy = policy(env.unwrapped.robot_info)
        elif hasattr(policy, "bind"):
            policy.bind(env.unwrapped.robot_info)
        rows = []
        t0 = time.perf_counter()
        steps = 0
        for i in tqdm(range(int(episodes)), desc=f"{name or type(policy).__name__} {env_id}",
                      disable=not progress, file=sys.stderr):
            obs, info = env.reset(seed=int(seed) + i)
            policy.reset(info)
            done = False
            while not done:
                obs, _, term, trunc, info = env.step(policy.act(obs))
                steps += 1
                done = term or trunc
            rows.append(info)
        wall = time.perf_counter() - t0
    finally:
        env.close()
    n = len(rows)
    per_link: dict[str, list[int]] = {}
    for r in rows:
        per_link.setdefault(r["target_link"], []).append(int(r["is_success"]))
    return {
        "env": env_id,
        "policy": name or type(policy).__name__,
        "episodes": n,
        "seed": int(seed),
        "success_rate": sum(r["is_success"] for r in rows) / n,
        "peak_force_median": _median([r["peak_force"] for r in rows]),
        "time_to_separation_median": _median([r["time_to_separation"] for r in rows]),
        "separation_rate": sum(r["separated"] for r in rows) / n,
        "time_to_clear_median": _median([r["time_to_clear"] for r in rows]),
        "clear_rate": sum(r["time_to_clear"] >= 0.0 for r in rows) / n,
        "recontact_rate": sum(r["recontacts"] > 0 for r in rows) / n,
        "damage_rate": sum(bool(r["damage"]) for r in rows) / n,
        "success_by_link": {k: float(np.mean(v)) for k, v in sorted(per_link.items())},
        "episodes_by_link": {k: len(v) for k, v in sorted(per_link.items())},
        "steps": steps,
        # per episode (seed i is seed + i): outcomes of two agents on the same seeds pair up
        "outcomes": ["success" if r["is_success"] else ("damage" if r["damage"] else "timeout")
                     for r in rows],
        "wall_s": round(wall, 1),
        "env_kwargs": {k: v for k, v in env_kwargs.items() if isinstance(v, str | int | float)},
    }


def baseline_factory(name: str) -> Callable:
    from touchloc.training.baselines import make_baseline

    return lambda robot: make_baseline(name, robot)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from touchloc.training.baselines import BASELINES

    parser.add_argument("--env", required=True, help=f"env id, one of {list(ENV_IDS)}")
    who = parser.add_mutually_exclusive_group(required=True)
    who.add_argument("--baseline", choices=sorted(BASELINES))
    who.add_argument("--policy", default=None,
                     help="a trained SB3 policy: run dir, model.zip, shipped name or env id "
                          "(see touchloc.training.policy)")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed + i")
    parser.add_argument("--localization", choices=["estimate", "oracle", "none"], default=None,
                        help="override the env's localization (default: what the baseline "
                             "is meant for)")
    parser.add_argument("--json", type=Path, default=None, help="write the metrics here")
    parser.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    from touchloc.training.baselines import BASELINES

    if args.env not in ENV_IDS:
        print(f"unknown env id {args.env!r}; ids are {list(ENV_IDS)}", file=sys.stderr)
        return 2
    if args.policy is not None:
        from touchloc.training.policy import SB3Policy

        policy = SB3Policy(args.policy)
        # default: the sensing the policy was trained with
        loc = args.localization or policy.env_kwargs.get("localization", "estimate")
        res = evaluate(args.env, policy, args.episodes, args.seed,
                       progress=not args.no_progress, name=policy.name, localization=loc)
    else:
        loc = args.localization or BASELINES[args.baseline].localization
        res = evaluate(args.env, baseline_factory(args.baseline), args.episodes, args.seed,
                       progress=not args.no_progress, name=args.baseline, localization=loc)
    text = json.dumps(res, indent=2)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    return 0
