"""Environment steps per second per id and localization mode.

Each row runs ``--steps`` env steps of a fixed scripted policy (``retreat_localized``, so the
contact phases that trigger the localizer are included) from seeded resets; ``steps/s`` counts
``step()`` wall time only, ``cpu steps/s`` the process CPU time of the same calls (what one
core gives when the machine is shared), ``with resets`` includes the resets (scenario sampling,
sensor tare and the nominal motion up to detection), ``physics_share`` the fraction of the
``step()`` time spent inside PyBullet's ``stepSimulation`` in the same steps (the physics floor:
unlike the rates, it hardly moves between machines). One process, one core.
"""

from __future__ import annotations

import time

import gymnasium as gym

from touchloc.envs import ENV_IDS
from touchloc.training.baselines import make_baseline

MODES = ("none", "estimate", "oracle")


def bench(env_id: str, localization: str, steps: int, seed: int) -> dict[str, float]:
    """One row: ``steps`` steps of ``retreat_localized`` on ``env_id`` (see the module
    docstring for the columns)."""
    env = gym.make(env_id, localization=localization)
    policy = make_baseline("retreat_localized", env.unwrapped.robot_info)
    sim = env.unwrapped.sim
    sim.time_physics = True
    t_step = t_reset = c_step = t_physics = 0.0
    n = contact_steps = episodes = 0
    try:
        while n < steps:
            t0 = time.perf_counter()
            obs, info = env.reset(seed=seed + episodes)
            t_reset += time.perf_counter() - t0
            policy.reset(info)
            episodes += 1
            done = False
            while not done and n < steps:
                a = policy.act(obs)
                p0 = sim.physics_time
                t0, c0 = time.perf_counter(), time.process_time()
                obs, _, term, trunc, info = env.step(a)
                t_step += time.perf_counter() - t0
                c_step += time.process_time() - c0
                t_physics += sim.physics_time - p0
                n += 1
                contact_steps += bool(info["detected"])
                done = term or trunc
    finally:
        env.close()
    return {"steps_per_s": n / t_step, "cpu_steps_per_s": n / max(c_step, 1e-9),
            "with_resets": n / (t_step + t_reset),
            "ms_per_step": 1e3 * t_step / n, "episodes": episodes,
            "detected_frac": contact_steps / n, "physics_share": t_physics / t_step}


def run(ids: tuple[str, ...] | None = None, modes: tuple[str, ...] | None = None,
        steps: int = 1000, seed: int = 0) -> list[dict]:
    """:func:`bench` for every id and localization mode (None: all); one dict per row with
    ``env`` and ``localization`` added."""
    ids = tuple(ids or ENV_IDS)
    modes = tuple(modes or MODES)
    bad = [i for i in ids if i not in ENV_IDS] + [m for m in modes if m not in MODES]
    if bad:
        raise ValueError(f"unknown env id or localization {bad}; ids are {list(ENV_IDS)}, "
                         f"localizations {list(MODES)}")
    if int(steps) < 1:
        raise ValueError(f"steps must be at least 1, got {steps}")
    return [{"env": env_id, "localization": mode, **bench(env_id, mode, int(steps), seed)}
            for env_id in ids for mode in modes]


def to_json(rows: list[dict]) -> dict[str, dict]:
    """``{env id: {localization: steps_per_s, ..., "physics_share": {localization: share}}}``
    of :func:`run`'s (or :func:`bench`'s, with ``env`` and ``localization``) rows."""
    out: dict[str, dict] = {}
    for r in rows:
        d = out.setdefault(r["env"], {"physics_share": {}})
        d[r["localization"]] = r["steps_per_s"]
        d["physics_share"][r["localization"]] = r["physics_share"]
    return {k: {**{m: v for m, v in d.items() if m != "physics_share"},
                "physics_share": d["physics_share"]} for k, d in out.items()}
