"""``touchloc bench sim``: physics rate, exact contact torques and the momentum observer.

Rates are measured in one run on one machine and are meant to be compared as ratios.
``tau_exact_vs_jacobian_max_rel`` is the largest relative gap between ``Σ Jᵀ f`` from the
reported contacts and the dynamics residual ``M q̈ + h − τ_cmd`` over every contact step of
the presses on links 3–7; ``observer_rel_error_p95`` is the 95th percentile of
``‖r − τ_ext‖ / ‖τ_ext‖`` over the last 5/K_O of each press (the observer has had 5/K_O to
settle on a steady force); false alarms count ``detect`` hits in free random motion with the
chosen sensor preset after the episode-start tare.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from touchloc.envs.arm import Arm
from touchloc.envs.contacts import contact_torque, contacts, dynamics_residual
from touchloc.envs.motion import random_motion
from touchloc.envs.observer import DEFAULT_GAIN, PRESETS, MomentumObserver, TorqueSensor
from touchloc.envs.scenarios import drive_into, press_scenario
from touchloc.envs.sim import Simulator

APPROACH, HOLD = 0.5, 0.4  # s


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="panda", help="shipped robot name or URDF path")
    parser.add_argument("--steps", type=int, default=3000, help="steps per rate measurement")
    parser.add_argument("--fa-steps", type=int, default=10_000, help="free steps for false alarms")
    parser.add_argument("--preset", default="panda", choices=sorted(PRESETS))
    parser.add_argument("--gain", type=float, default=DEFAULT_GAIN, help="observer K_O, 1/s")
    parser.add_argument("--false-alarm-rate", type=float, default=1e-6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="write the results here")


def _rate(n: int, seconds: float) -> float:
    return n / seconds if seconds > 0 else float("inf")


def run(args: argparse.Namespace) -> int:
    print(
        f"touchloc bench sim: robot={args.robot} seed={args.seed} preset={args.preset} "
        f"K_O={args.gain}/s false_alarm_rate={args.false_alarm_rate}"
    )
    rng = np.random.default_rng(args.seed)
    seeds = rng.integers(0, 2**31, size=3)
    print(f"seeds: motion={seeds[0]} sensor={seeds[1]} false-alarm motion={seeds[2]}")
    out: dict[str, float] = {}
    with Simulator() as sim, tqdm(total=5, desc="bench sim", unit="phase") as bar:
        arm = Arm(sim, args.robot)
        links = [li for li in range(2, 7) if li < len(arm.link_names)]

        # 1. free motion, without and with the observer (same trajectory seed)
        for key, with_observer in (("steps_per_s_free", False), ("steps_per_s_observer", True)):
            arm.reset(arm.home)
            observer = MomentumObserver(arm, args.gain) if with_observer else None
            t0 = time.perf_counter()
            for _ in random_motion(arm, args.steps, np.random.default_rng(seeds[0])):
                if observer is not None:
                    observer.update()
            out[key] = _rate(args.steps, time.perf_counter() - t0)
            bar.update()

        # 2. presses on links 3..7: ground truth vs residual, observer vs ground truth
        rel_exact, rel_obs, t_contact, n_contact = [], [], 0.0, 0
        n_total = round((APPROACH + HOLD) / sim.timestep)
        window = round(5.0 / args.gain / sim.timestep)
        for li in links:
            q0, q1, obstacle = press_scenario(arm, li)
            observer = MomentumObserver(arm, args.gain)
            hold_start = round(APPROACH / sim.timestep)
            t_hold = time.perf_counter()
            for k in drive_into(arm, q0, q1, APPROACH, HOLD):
                pts = contacts(arm)
                tau = contact_torque(arm, pts)
                r = observer.update()
                if not pts:
                    continue
                res = dynamics_residual(arm)
                rel_exact.append(np.linalg.norm(tau - res) / np.linalg.norm(res))
                if k >= n_total - window:
                    rel_obs.append(np.linalg.norm(r - tau) / np.linalg.norm(tau))
                if k == hold_start:
                    t_hold = time.perf_counter()
            t_contact += time.perf_counter() - t_hold
            n_contact += n_total - hold_start
            sim.remove_body(obstacle.name)
        bar.update()
        # rate of bare physics in contact: the last press again, stepping only
        q0, q1, obstacle = press_scenario(arm, links[-1])
        for _ in drive_into(arm, q0, q1, APPROACH, 0.0):
            pass
        t0 = time.perf_counter()
        sim.step(args.steps)
        n_pts = len(contacts(arm))
        out["steps_per_s_contact"] = _rate(args.steps, time.perf_counter() - t0)
        sim.remove_body(obstacle.name)
        bar.update()

        # 3. false alarms in free random motion with the sensor model
        arm.reset(arm.home)
        observer = MomentumObserver(arm, args.gain)
        sensor = TorqueSensor(
            arm.dof, args.preset, rng=np.random.default_rng(seeds[1]), dt=sim.timestep
        )
        while not sensor.ready:
            sim.step()
            sensor.read(observer.update())
        from touchloc.localize.detect import detect

        alarms = 0
        motion = random_motion(
            arm, args.fa_steps, np.random.default_rng(seeds[2]), segment=1.0, reach=0.5
        )
        for _ in motion:
            hit, _, _ = detect(
                sensor.read(observer.update()), sensor.noise_std, args.false_alarm_rate
            )
            alarms += hit
        bar.update()

    out["tau_exact_vs_jacobian_max_rel"] = float(np.max(rel_exact))
    out["observer_rel_error_p95"] = float(np.percentile(rel_obs, 95))
    out["false_alarms_per_10k_steps"] = alarms * 10_000 / args.fa_steps
    rows = [
        ("physics steps/s, free motion (controller)", f"{out['steps_per_s_free']:,.0f}"),
        (f"physics steps/s, in contact ({n_pts} pts)", f"{out['steps_per_s_contact']:,.0f}"),
        ("steps/s, free motion + observer", f"{out['steps_per_s_observer']:,.0f}"),
        ("steps/s, contact + ground truth + observer", f"{_rate(n_contact, t_contact):,.0f}"),
        (
            "observer cost, free / observer rate",
            f"{out['steps_per_s_free'] / out['steps_per_s_observer']:.2f}x",
        ),
        (f"Σ Jᵀf vs residual, median rel ({len(rel_exact)} steps)", f"{np.median(rel_exact):.1e}"),
        ("Σ Jᵀf vs residual, max rel", f"{out['tau_exact_vs_jacobian_max_rel']:.1e}"),
        (f"observer vs exact, median rel ({len(rel_obs)} steps)", f"{np.median(rel_obs):.2%}"),
        ("observer vs exact, p95 rel", f"{out['observer_rel_error_p95']:.2%}"),
        (
            f"false alarms / 10k steps (noise_std {sensor.noise_std:.4f} N·m)",
            f"{out['false_alarms_per_10k_steps']:.1f}",
        ),
    ]
    width = max(len(r[0]) for r in rows)
    print()
    for name, value in rows:
        print(f"{name:<{width}}  {value:>10}")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
        print(f"\nwrote {args.json}")
    return 0
