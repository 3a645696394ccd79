"""Evaluation (``touchloc evaluate``): a policy or baseline over N seeded episodes, its metrics.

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
and ``act(obs)``, or a callable ``robot_info -> policy``; an SB3 model only has to be wrapped
in such an object (:class:`touchloc.training.policy.SB3Policy`).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import touchloc.envs  # noqa: F401  (registers the ids)
from touchloc.envs import ENV_IDS
from touchloc.training.policy import check_observation_shape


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
        else:
            check_observation_shape(policy, env)
            if hasattr(policy, "bind"):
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
