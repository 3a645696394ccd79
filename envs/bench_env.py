"""``touchloc bench env``: environment steps per second per id and localization mode.

Each row runs ``--steps`` env steps of a fixed scripted policy (``retreat_localized``, so the
contact phases that trigger the localizer are included) from seeded resets; ``steps/s`` counts
``step()`` wall time only, ``cpu steps/s`` the process CPU time of the same calls (what one
core gives when the machine is shared), ``with resets`` includes the resets (scenario sampling,
sensor tare and the nominal motion up to detection). One process, one core.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym

from touchloc.envs import ENV_IDS

MODES = ("none", "estimate", "oracle")


def bench(env_id: str, localization: str, steps: int, seed: int) -> dict[str, float]:
    from touchloc.training.baselines import make_baseline

    env = gym.make(env_id, localization=localization)
    policy = make_baseline("retreat_localized", env.unwrapped.robot_info)
    t_step = t_reset = c_step = 0.0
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
                t0, c0 = time.perf_counter(), time.process_time()
                obs, _, term, trunc, info = env.step(a)
                t_step += time.perf_counter() - t0
                c_step += time.process_time() - c0
                n += 1
                contact_steps += bool(info["detected"])
                done = term or trunc
    finally:
        env.close()
    return {"steps_per_s": n / t_step, "cpu_steps_per_s": n / max(c_step, 1e-9),
            "with_resets": n / (t_step + t_reset),
            "ms_per_step": 1e3 * t_step / n, "episodes": episodes,
            "detected_frac": contact_steps / n}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", action="append", choices=list(ENV_IDS), default=None,
                        help="id to bench (repeatable; default all)")
    parser.add_argument("--localization", action="append", choices=list(MODES), default=None)
    parser.add_argument("--steps", type=int, default=1000, help="env steps per row")
    parser.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> int:
    ids = args.env or list(ENV_IDS)
    modes = args.localization or list(MODES)
    print(f"touchloc bench env: {args.steps} steps per row, seed {args.seed}, "
          f"policy retreat_localized, one process")
    head = f"{'env':32s} {'localization':>12s} {'steps/s':>9s} {'cpu steps/s':>11s} " \
           f"{'with resets':>11s} " \
           f"{'ms/step':>8s} {'episodes':>8s} {'detected':>8s}"
    print(head)
    print("-" * len(head))
    for env_id in ids:
        for mode in modes:
            r = bench(env_id, mode, args.steps, args.seed)
            print(f"{env_id:32s} {mode:>12s} {r['steps_per_s']:9.0f} "
                  f"{r['cpu_steps_per_s']:11.0f} {r['with_resets']:11.0f} "
                  f"{r['ms_per_step']:8.2f} {r['episodes']:8d} {r['detected_frac']:8.1%}",
                  flush=True)
    return 0
