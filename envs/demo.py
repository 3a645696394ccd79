"""``touchloc demo``: one PandaRecovery episode with ``retreat_localized`` (or ``--policy``).

Prints where the arm was really hit and where the localizer put it, then the outcome, and
saves a picture of the moment of detection: the scene, a close-up of the contact (blue:
estimated, green: true, orange dots: the uncertainty region), and the joint torques the arm
felt next to those the estimated contact explains.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="touchloc/PandaRecovery-v0")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--policy", default=None,
                        help="a trained policy instead of retreat_localized: a shipped name, "
                             "run directory, model.zip, or 'default' (needs the train extra)")
    parser.add_argument("--out", type=Path, default=Path("touchloc_demo.png"),
                        help="PNG of the moment of contact ('' for none)")


def run(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import touchloc.envs  # noqa: F401
    from touchloc.training.baselines import make_baseline

    t0 = time.perf_counter()
    if args.out is not None and str(args.out) == "":
        args.out = None
    env = gym.make(args.env, render_mode="rgb_array" if args.out else None)
    try:
        u = env.unwrapped
        obs, info = env.reset(seed=args.seed)
        sc = u.scenario
        print(f"{args.env} seed {args.seed}: {sc.shape_name} obstacle {sc.shape} at "
              f"{np.round(sc.p_WO, 3).tolist()} m, hit at {sc.s_contact:.0%} of the nominal path")
        est = u.last_estimate
        tc = u.true_contact or {}
        t_det = (u.sim.n_steps - u.episode.n_motion) * u.sim.timestep
        print(f"detected at t = {t_det:.3f} s after the start of motion "
              f"(statistic {u.episode.statistic:.0f} > {u.sensing.threshold:.0f})")
        print(f"  true contact      link {tc.get('link', '-'):18s} p_W = "
              f"{np.round(tc.get('p_W', np.zeros(3)), 3).tolist()} m")
        h = u.last_hypothesis
        if est is not None and h is not None:
            err = np.linalg.norm(h.point_world - tc.get("p_W", np.zeros(3)))
            print(f"  estimated contact link {h.link:18s} p_W = "
                  f"{np.round(h.point_world, 3).tolist()} m  (error {1e3 * err:.0f} mm, "
                  f"normal {np.round(h.normal_world, 2).tolist()}, link confidence "
                  f"{h.confidence:.2f}, {est.stats.get('time_ms', float('nan')):.1f} ms)")
        else:
            print("  estimated contact: none")
        print(f"  contact force at detection {tc.get('force', float('nan')):.1f} N")
        shots = _snapshots(env, est, tc) if args.out else None
        if args.policy:
            from touchloc.training.policy import load_policy

            policy = load_policy(args.env if args.policy == "default" else args.policy)
            policy.bind(u.robot_info)
            name = f"policy {args.policy}"
        else:
            policy = make_baseline("retreat_localized", u.robot_info)
            name = "retreat_localized"
        policy.reset(info)
        done, steps, ret = False, 0, 0.0
        trace = {"t": [0.0], "clearance": [0.0 if u.in_contact else u.episode.clear],
                 "force": [tc.get("force", 0.0)],
                 "goal": [float(np.linalg.norm(u.arm.q - sc.q_goal))]}
        while not done:
            obs, r, term, trunc, info = env.step(policy.act(obs))
            ret += r
            steps += 1
            done = term or trunc
            trace["t"].append(steps * u.robot_info.control_dt)
            trace["clearance"].append(info["clearance"])
            trace["force"].append(info["contact_force"])
            trace["goal"].append(float(np.linalg.norm(u.arm.q - sc.q_goal)))
        outcome = "SUCCESS" if info["is_success"] else (
            f"damage: {info['damage']}" if info["damage"] else "time limit")
        print(f"outcome: {outcome} after {steps} steps ({steps * u.robot_info.control_dt:.2f} s);"
              f" separated after {info['time_to_separation']:.3f} s, re-contacts "
              f"{info['recontacts']}, peak force while recovering {info['peak_force']:.1f} N, "
              f"return {ret:.1f}")
        if shots is not None:
            _figure(args.out, shots, trace, env, est, tc, f"{name}: {outcome}")
            print(f"picture: {args.out}")
    finally:
        env.close()
    print(f"wall time {time.perf_counter() - t0:.1f} s")
    return 0


def _snapshots(env, est, tc: dict) -> dict:
    """Scene and close-up renders, τ̂ and the τ the estimate explains, at detection."""
    from touchloc.envs.render import Renderer

    u = env.unwrapped
    env.render()  # places the env's own markers
    p_true = tc.get("p_W")
    h = u.last_hypothesis  # the estimate's hypothesis the observation shows
    p_est = None if h is None else h.point_world
    centre = p_true if p_true is not None else (p_est if p_est is not None else np.zeros(3))
    cam = u.config.camera
    wide = Renderer(u.sim, dict(target=tuple(0.5 * (np.asarray(centre) + cam["target"])),
                                distance=0.7 * cam.get("distance", 2.0), yaw=cam.get("yaw", 45.0),
                                pitch=cam.get("pitch", -30.0)), 480, 360)
    scene = wide.rgb()
    for body in wide.markers:
        u.sim.client.removeBody(body)
    close = Renderer(u.sim, dict(target=tuple(centre), distance=0.45), 480, 360)
    # look across the contact (along the surface, a little from the obstacle's side) so that
    # neither the obstacle nor the link hides the contact point
    n_W = np.asarray(tc.get("n_W", (1.0, 0.0, 0.0)), float)
    side = np.cross(n_W, (0.0, 0.0, 1.0))
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.array([0, 1.0, 0])
    eye = centre + 0.42 * (0.85 * side + 0.35 * n_W + 0.35 * np.array([0.0, 0.0, 1.0]))
    close.view = u.sim.client.computeViewMatrix(
        cameraEyePosition=eye.tolist(), cameraTargetPosition=list(map(float, centre)),
        cameraUpVector=[0.0, 0.0, 1.0])
    region = np.asarray(est.region) if est is not None and est.best is not None else None
    dots = []
    if region is not None and len(region):
        # a few region points as tiny visual-only spheres (TinyRenderer draws no debug lines)
        pick = region[np.linspace(0, len(region) - 1, min(len(region), 40)).astype(int)]
        dots = [close._marker((1.0, 0.55, 0.0, 1.0), 0.004) for _ in pick]
        for body, pos in zip(dots, pick, strict=True):
            u.sim.client.resetBasePositionAndOrientation(body, [float(x) for x in pos],
                                                         (0.0, 0.0, 0.0, 1.0))
    close.mark(p_est, p_true)
    zoom = close.rgb()
    for body in dots + close.markers:
        u.sim.client.removeBody(body)
    tau_fit = None
    if h is not None:
        tau_fit = u.model.torque(u.arm.q, h.link, h.point_world, h.force_world)
    return {"scene": scene, "zoom": zoom, "tau": u.episode.tau.copy(), "tau_fit": tau_fit,
            "p_est": p_est, "p_true": p_true}


def _figure(path: Path, shots: dict, trace: dict, env, est, tc: dict, outcome: str) -> None:
    """The detection moment (scene, close-up, torques) and the recovery, as one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    u = env.unwrapped
    p_est, p_true = shots["p_est"], shots["p_true"]
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.4),
                             gridspec_kw={"width_ratios": [1.15, 1.15, 1, 1]})
    ax1, ax2, ax3, ax4 = axes
    ax1.imshow(shots["scene"])
    ax1.set_title("the moment of detection")
    ax2.imshow(shots["zoom"])
    ax2.set_title("close-up: estimated (blue), true (green),\nuncertainty region (orange)")
    for ax in (ax1, ax2):
        ax.set_axis_off()
    n = len(shots["tau"])
    x = np.arange(1, n + 1)
    ax3.bar(x - 0.2, shots["tau"], 0.4, label="felt: τ̂ (observer + sensor)")
    if shots["tau_fit"] is not None:
        ax3.bar(x + 0.2, shots["tau_fit"], 0.4, label="explained by the estimate")
    ax3.axhline(0, color="k", lw=0.6)
    ax3.set_xlabel("joint")
    ax3.set_ylabel("N·m")
    ax3.set_title("joint torques at detection")
    ax3.legend(fontsize=8)
    t = np.asarray(trace["t"])
    ax4.plot(t, 100 * np.asarray(trace["clearance"]), label="clearance to obstacle (cm)")
    ax4.plot(t, 10 * np.asarray(trace["goal"]), label="distance to goal (0.1 rad)")
    ax4.axhline(0, color="k", lw=0.6)
    ax4.set_xlabel("s after detection")
    ax4.set_title(f"recovery, {outcome}")
    ax4.legend(fontsize=8)
    err = (np.linalg.norm(p_est - p_true) * 1e3
           if p_est is not None and p_true is not None else float("nan"))
    fig.suptitle(f"{u.spec.id if u.spec else 'touchloc'}: hit on {tc.get('link', '?')}, "
                 f"localized on {h.link if (h := u.last_hypothesis) is not None else '-'}, "
                 f"error {err:.0f} mm")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
