"""End to end (``touchloc bench e2e``): simulated collisions, τ̂ from the momentum observer
and sensor, localized.

Each trial puts a sphere on the path a chosen link sweeps between two random configurations,
drives the arm into it under computed-torque control, and hands the sensor's reading of the
observer's estimate to the :class:`~touchloc.localize.Localizer`. The truth is PyBullet's own
contact points on the arm (force-weighted mean) and the link they lie on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from touchloc.envs.arm import Arm
from touchloc.envs.contacts import contacts
from touchloc.envs.observer import MomentumObserver, TorqueSensor
from touchloc.envs.scenarios import drive_into, obstacle_on_path
from touchloc.envs.sim import Simulator


@dataclass
class PressResult:
    """One trial: the link aimed at and touched, the localizer's answer, and the errors."""

    target: str
    true_link: str
    est_link: str | None
    detected: bool
    p_W_true: np.ndarray
    p_W_est: np.ndarray | None
    error_m: float
    force_N: float
    in_region: bool
    links_touched: int = 1


def press_trial(
    robot: str,
    link: str,
    localizer,
    rng: np.random.Generator,
    preset: str = "panda",
    approach_s: float = 0.4,
    hold_s: float = 0.15,
    tries: int = 20,
) -> PressResult:
    """Drive ``link`` of ``robot`` into a sphere and localize from the observer's τ̂."""
    with Simulator() as sim:
        arm = Arm(sim, robot)
        li = arm.link_index(link)
        span = arm.upper - arm.lower
        for _ in range(tries):
            q0 = arm.lower + span * rng.uniform(0.25, 0.75, arm.dof)
            step = rng.normal(size=arm.dof)
            q1 = np.clip(q0 + 0.8 * step / np.linalg.norm(step), arm.lower + 0.1, arm.upper - 0.1)
            at = rng.uniform(0.5, 0.8)
            try:
                obstacle_on_path(arm, li, q0, q1, radius=rng.uniform(0.02, 0.06), at=at)
                break
            except ValueError:
                continue
        else:
            raise RuntimeError(f"could not place an obstacle on the path of {link}")
        q_press = q0 + (at + 0.04) * (q1 - q0)
        arm.reset(q0)
        arm.hold(q0)
        observer = MomentumObserver(arm)
        sensor = TorqueSensor(arm.dof, preset, rng)
        while not sensor.ready:  # tare at rest, as a robot does at start-up
            sim.step()
            sensor.read(observer.update())
        tau_hat = np.zeros(arm.dof)
        for _ in drive_into(arm, q0, q_press, approach_s, hold_s):
            tau_hat = sensor.read(observer.update())
        pts = contacts(arm)
        q = arm.q.copy()
    if not pts:
        raise RuntimeError(f"no contact after driving {link} into the obstacle")
    by_link: dict[str, list] = {}
    for c in pts:
        by_link.setdefault(c.link, []).append(c)
    true_link = max(by_link, key=lambda k: sum(c.normal_force for c in by_link[k]))
    on = by_link[true_link]
    w = np.array([c.normal_force for c in on])
    p_true = (w[:, None] * np.array([c.p_WC for c in on])).sum(0) / w.sum()
    force = float(np.linalg.norm(sum(c.f_W for c in pts)))
    est = localizer.localize(q, tau_hat)
    if est.best is None:
        return PressResult(link, true_link, None, False, p_true, None, np.inf, force, False,
                           len(by_link))
    err = float(np.linalg.norm(est.best.point_world - p_true))
    inside = est.region.contains(true_link, p_true, tol=0.02)
    return PressResult(link, true_link, est.best.link, bool(est.detected), p_true,
                       est.best.point_world, err, force, inside, len(by_link))


def summarize(results: list[PressResult], tol_m: float = 0.02) -> dict[str, dict[str, float]]:
    """Per touched link: trials, correct-link %, within-``tol_m`` %, median error (mm).

    Trials that touched several links at once break the single-contact hypothesis the
    localizer tests; they are counted under ``"multi-link"`` and left out of the rest.
    """
    out: dict[str, dict[str, float]] = {}
    multi = [r for r in results if r.links_touched > 1]
    results = [r for r in results if r.links_touched == 1]
    for link in sorted({r.true_link for r in results}):
        rs = [r for r in results if r.true_link == link]
        ok = [r for r in rs if r.est_link == r.true_link]
        errs = np.array([r.error_m for r in rs])
        out[link] = {
            "trials": float(len(rs)),
            "correct_link_pct": 100.0 * len(ok) / len(rs),
            "within_tol_pct": 100.0 * float(np.mean(errs <= tol_m)),
            "err_mm_median": 1e3 * float(np.median(errs)),
            "detected_pct": 100.0 * float(np.mean([r.detected for r in rs])),
            "in_region_pct": 100.0 * float(np.mean([r.in_region for r in rs])),
        }
    if multi:
        out["multi-link"] = {"trials": float(len(multi))}
    return out


def run(robot: str = "curved", links: tuple[str, ...] = ("link5", "link6", "link7"),
        trials: int = 20, seed: int = 0, preset: str = "panda", surface: str = "visual",
        strategy: str | None = None, progress: bool = True) -> dict:
    """``trials`` presses per link of ``robot`` (shipped name or URDF path), localized with
    ``surface`` and ``strategy`` (None: the localizer's default); returns the settings and
    :func:`summarize`'s table under ``"links"``."""
    from tqdm import tqdm

    from touchloc.envs.arm import resolve_urdf
    from touchloc.envs.observer import sensor_spec
    from touchloc.localize import Localizer, RobotModel

    if int(trials) < 1:
        raise ValueError(f"trials must be at least 1, got {trials}")
    model = RobotModel.from_urdf(resolve_urdf(robot), surface=surface)
    kw = {"strategy": strategy} if strategy else {}
    loc = Localizer(model, friction=0.5, noise_std=sensor_spec(preset).noise_std, **kw)
    rng = np.random.default_rng(seed)
    results = []
    for link in tqdm(links, desc="links", leave=False, disable=not progress):
        for _ in tqdm(range(int(trials)), desc=link, leave=False, disable=not progress):
            results.append(press_trial(robot, link, loc, rng, preset=preset))
    return {"robot": str(robot), "seed": seed, "surface": surface, "preset": preset,
            "links": summarize(results)}
