"""``touchloc demo``: one PandaRecovery episode with ``retreat_localized``.

Prints where the arm was really hit and where the localizer put it, then the outcome, and
saves a picture of the moment of detection (blue: estimated contact, green: true contact).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="touchloc/PandaRecovery-v0")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None, help="PNG of the moment of contact")


def run(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import touchloc.envs  # noqa: F401
    from touchloc.training.baselines import make_baseline

    t0 = time.perf_counter()
    env = gym.make(args.env, render_mode="rgb_array" if args.out else None)
    try:
        u = env.unwrapped
        obs, info = env.reset(seed=args.seed)
        sc = u.scenario
        print(f"{args.env} seed {args.seed}: {sc.shape_name} obstacle {sc.shape} at "
              f"{np.round(sc.p_WO, 3).tolist()} m, hit at {sc.s_contact:.0%} of the nominal path")
        est = u.last_estimate
        tc = u.true_contact or {}
        print(f"detected at t = {u.sim.time - u.t_motion:.3f} s after the start of motion "
              f"(statistic {u.statistic:.0f} > {u._threshold:.0f})")
        print(f"  true contact      link {tc.get('link', '-'):18s} p_W = "
              f"{np.round(tc.get('p_W', np.zeros(3)), 3).tolist()} m")
        if est is not None and est.best is not None:
            err = np.linalg.norm(est.best.point_world - tc.get("p_W", np.zeros(3)))
            print(f"  estimated contact link {est.best.link:18s} p_W = "
                  f"{np.round(est.best.point_world, 3).tolist()} m  (error {1e3 * err:.0f} mm, "
                  f"normal {np.round(est.best.normal_world, 2).tolist()}, link confidence "
                  f"{est.best.confidence:.2f}, {est.stats.get('time_ms', float('nan')):.1f} ms)")
        else:
            print("  estimated contact: none")
        if args.out:
            import matplotlib.image

            args.out.parent.mkdir(parents=True, exist_ok=True)
            matplotlib.image.imsave(args.out, env.render())
            print(f"picture of the moment of detection: {args.out}")
        policy = make_baseline("retreat_localized", u.robot_info)
        policy.reset(info)
        done, steps, ret = False, 0, 0.0
        while not done:
            obs, r, term, trunc, info = env.step(policy.act(obs))
            ret += r
            steps += 1
            done = term or trunc
        outcome = "SUCCESS" if info["is_success"] else (
            f"damage: {info['damage']}" if info["damage"] else "time limit")
        print(f"outcome: {outcome} after {steps} steps ({steps * u.robot_info.control_dt:.2f} s);"
              f" separated after {info['time_to_separation']:.3f} s, re-contacts "
              f"{info['recontacts']}, peak force {info['peak_force']:.1f} N, return {ret:.1f}")
    finally:
        env.close()
    print(f"wall time {time.perf_counter() - t0:.1f} s")
    return 0
