"""Physics rate, exact contact torques and the momentum observer.

Rates are measured in one run on one machine and are meant to be compared as ratios.
``tau_exact_vs_jacobian_max_rel`` is the largest relative gap between ``Σ Jᵀ f`` from the
reported contacts and the dynamics residual ``M q̈ + h − τ_cmd`` over every contact step of
the presses on links 3–7; ``observer_rel_error_p95`` is the 95th percentile of
``‖r − τ_ext‖ / ‖τ_ext‖`` over the last 5/K_O of each press (the observer has had 5/K_O to
settle on a steady force); false alarms count ``detect`` hits in free random motion with the
chosen sensor preset after the episode-start tare.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from touchloc.envs.arm import Arm
from touchloc.envs.contacts import contact_torque, contacts, dynamics_residual
from touchloc.envs.motion import random_motion
from touchloc.envs.observer import DEFAULT_GAIN, PRESETS, MomentumObserver, TorqueSensor
from touchloc.envs.scenarios import drive_into, press_scenario
from touchloc.envs.sim import Simulator

APPROACH, HOLD = 0.5, 0.4  # s


def _rate(n: int, seconds: float) -> float:
    return n / seconds if seconds > 0 else float("inf")


@dataclass
class SimBenchResult:
    """``bench sim``'s measurements: ``values`` (the JSON record: rates in steps/s, the
    largest gap between Σ Jᵀf and the dynamics residual, the observer's p95 relative error,
    false alarms per 10k steps) and ``rows`` (label, formatted value) for a table."""

    values: dict[str, float]
    rows: list[tuple[str, str]]
    seeds: dict[str, int] = field(default_factory=dict)


def run(robot: str = "panda", steps: int = 3000, fa_steps: int = 10_000, preset: str = "panda",
        gain: float = DEFAULT_GAIN, false_alarm_rate: float = 1e-6, seed: int = 0,
        progress: bool = True) -> SimBenchResult:
    """Measure physics rates, exact contact torques, the observer and false alarms (see the
    module docstring) on ``robot`` (a shipped name or URDF path)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown sensor preset {preset!r}; presets are {sorted(PRESETS)}")
    if steps < 1 or fa_steps < 1:
        raise ValueError("steps and fa_steps must be at least 1")
    rng = np.random.default_rng(seed)
    seeds = rng.integers(0, 2**31, size=3)
    out: dict[str, float] = {}
    with Simulator() as sim, tqdm(total=5, desc="bench sim", unit="phase",
                                  disable=not progress) as bar:
        arm = Arm(sim, robot)
        links = [li for li in range(2, 7) if li < len(arm.link_names)]

        # 1. free motion, without and with the observer (same trajectory seed)
        for key, with_observer in (("steps_per_s_free", False), ("steps_per_s_observer", True)):
            arm.reset(arm.home)
            observer = MomentumObserver(arm, gain) if with_observer else None
            t0 = time.perf_counter()
            for _ in random_motion(arm, steps, np.random.default_rng(seeds[0])):
                if observer is not None:
                    observer.update()
            out[key] = _rate(steps, time.perf_counter() - t0)
            bar.update()

        # 2. presses on links 3..7: ground truth vs residual, observer vs ground truth
        rel_exact, rel_obs, t_contact, n_contact = [], [], 0.0, 0
        n_total = round((APPROACH + HOLD) / sim.timestep)
        window = round(5.0 / gain / sim.timestep)
        for li in links:
            q0, q1, obstacle = press_scenario(arm, li)
            observer = MomentumObserver(arm, gain)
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
        sim.step(steps)
        n_pts = len(contacts(arm))
        out["steps_per_s_contact"] = _rate(steps, time.perf_counter() - t0)
        sim.remove_body(obstacle.name)
        bar.update()

        # 3. false alarms in free random motion with the sensor model
        arm.reset(arm.home)
        observer = MomentumObserver(arm, gain)
        sensor = TorqueSensor(
            arm.dof, preset, rng=np.random.default_rng(seeds[1]), dt=sim.timestep
        )
        while not sensor.ready:
            sim.step()
            sensor.read(observer.update())
        from touchloc.localize.detect import detect

        alarms = 0
        motion = random_motion(
            arm, fa_steps, np.random.default_rng(seeds[2]), segment=1.0, reach=0.5
        )
        for _ in motion:
            hit, _, _ = detect(
                sensor.read(observer.update()), sensor.noise_std, false_alarm_rate
            )
            alarms += hit
        bar.update()

    out["tau_exact_vs_jacobian_max_rel"] = float(np.max(rel_exact))
    out["observer_rel_error_p95"] = float(np.percentile(rel_obs, 95))
    out["false_alarms_per_10k_steps"] = alarms * 10_000 / fa_steps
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
    names = ("motion", "sensor", "false-alarm motion")
    return SimBenchResult(out, rows, {k: int(v) for k, v in zip(names, seeds)})
