"""End to end (``touchloc bench e2e``): simulated collisions, τ̂ from the momentum observer
and sensor, localized at detection and fused over the rest of the contact; and false alarms in
free motion.

Each trial puts a sphere on the path a chosen link sweeps between two random configurations,
drives the arm into it under computed-torque control with the preset's sensing (sensor model
and, for presets that have one, the robot's model error: :class:`~touchloc.envs.sensing.
Sensing`), and hands the reading at the first detection to the
:class:`~touchloc.localize.Localizer`. The truth is PyBullet's own contact points on the arm
at that step (force-weighted mean) and the link they lie on. The press goes on after the
detection (to its end point, then a hold): from the detection on, every control step's
reading is fed to the localizer's fusion (``loc.update`` after ``loc.reset()``) while the
contact lasts, i.e. until the detector stops firing, the arm leaves the sphere, the press
ends, or ``fuse_steps`` readings were fed; the last fused estimate is scored against the
contact points of the last step it fuses (where it poses its answer). The free-motion runs are the
robot's task motions (its robot.yaml's start box, move lengths and speed) with no obstacle:
every detection there is a false alarm.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from touchloc.envs.arm import Arm
from touchloc.envs.contacts import contacts
from touchloc.envs.model_error import task_moves
from touchloc.envs.scenarios import drive_into, obstacle_on_path
from touchloc.envs.sensing import Sensing
from touchloc.envs.sim import Simulator

#: the detector's false-alarm rate per test, as in the recovery envs
FALSE_ALARM = 1e-6


@dataclass
class PressResult:
    """One trial: the link aimed at and touched, the localizer's answer, and the errors.

    ``links_touched``: links in contact (0: the press missed the sphere); ``delay_ms``: from
    the first physical contact to the detection (-1: never detected);
    ``early``: the detector fired before any contact (a false alarm on the approach)."""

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
    delay_ms: float = -1.0
    early: bool = False
    #: the fused estimate at the end of the contact: its link (None: no fusion), the link
    #: touched at the last step it fuses, its error (m) against that step's contact point, the
    #: samples it fuses
    #: (``est.n_samples``) and the readings fed (one per control step from the detection on)
    fused_link: str | None = None
    fused_true_link: str = ""
    fused_error_m: float = np.inf
    fused_samples: int = 0
    fused_updates: int = 0


def _truth(pts: list) -> tuple[str, np.ndarray, float, int]:
    by_link: dict[str, list] = {}
    for c in pts:
        by_link.setdefault(c.link, []).append(c)
    true_link = max(by_link, key=lambda k: sum(c.normal_force for c in by_link[k]))
    on = by_link[true_link]
    w = np.array([c.normal_force for c in on])
    p_true = (w[:, None] * np.array([c.p_WC for c in on])).sum(0) / max(w.sum(), 1e-12)
    force = float(np.linalg.norm(sum(c.f_W for c in pts)))
    return true_link, p_true, force, len(by_link)


def _kept(localizer, q: np.ndarray, q_kept: np.ndarray, est) -> bool:
    # did this update keep its sample (the fused answer is then posed at its q)? The fusion
    # keeps none within fusion_move of the last kept configuration, unless it restarted on
    # it; the particle filter steps on every sample
    return (localizer.particle_filter is not None or bool(est.stats.get("restarted", 0.0))
            or float(np.abs(q - q_kept).max()) >= localizer.fusion_move)


def press_trial(
    robot: str | Path,
    link: str,
    localizer,
    rng: np.random.Generator,
    preset: str = "panda",
    approach_s: float = 0.4,
    hold_s: float = 0.15,
    tries: int = 20,
    at: str = "detection",
    speed: float | None = None,
    fuse_steps: int = 200,
) -> PressResult:
    """Drive ``link`` of ``robot`` into a sphere and localize from the sensed τ̂: at the first
    detection after the first contact (``at="detection"``), or at the end of the press
    (``at="press"``). The approach takes ``approach_s``, or with ``speed`` (rad/s) the time
    of a smoothstep whose peak joint speed is ``speed`` (the robot's nominal speed: the
    detector's noise model is set for the task's speeds, DESIGN §4.7).

    With ``at="detection"`` the press goes on after the detection and ``localizer.update``
    fuses each control step's (q, τ̂) from the detection on, while the detector fires and the
    arm touches the sphere, at most ``fuse_steps`` of them (0: no fusion); the result's
    ``fused_*`` fields score its last estimate against the contact at the last step it
    fuses. The
    estimate at detection is the same as without the fusion (the simulation up to it is)."""
    if at not in ("detection", "press"):
        raise ValueError(f"at must be 'detection' or 'press', got {at!r}")
    if int(fuse_steps) < 0:
        raise ValueError(f"fuse_steps must be >= 0, got {fuse_steps}")
    with Simulator() as sim:
        arm = Arm(sim, robot)
        li = arm.link_index(link)
        span = arm.upper - arm.lower
        for _ in range(tries):
            q0 = arm.lower + span * rng.uniform(0.25, 0.75, arm.dof)
            step = rng.normal(size=arm.dof)
            q1 = np.clip(q0 + 0.8 * step / np.linalg.norm(step), arm.lower + 0.1, arm.upper - 0.1)
            frac = rng.uniform(0.5, 0.8)
            try:
                obstacle_on_path(arm, li, q0, q1, radius=rng.uniform(0.02, 0.06), at=frac)
                break
            except ValueError:
                continue
        else:
            raise RuntimeError(f"could not place an obstacle on the path of {link}")
        q_press = q0 + (frac + 0.04) * (q1 - q0)
        if speed is not None:
            approach_s = 1.5 * float(np.abs(q_press - q0).max()) / speed
        arm.reset(q0)
        arm.hold(q0)
        sensing = Sensing(arm, preset, FALSE_ALARM)
        sensing.reset(int(rng.integers(2**62)))
        for _ in range(sensing.tare_steps):  # tare at rest, as a robot does at start-up
            sim.step()
            sensing.read()
        tau_hat = np.zeros(arm.dof)
        k_contact = k_detect = None
        early = False
        pts: list = []
        fused, end_pts, q_kept, n_fed = None, [], None, 0
        for k in drive_into(arm, q0, q_press, approach_s, hold_s):
            r = sensing.read()
            if fused is not None:  # the contact goes on: fuse its readings while it lasts
                now = contacts(arm)
                if not (r.detected and now) or n_fed >= fuse_steps:
                    break
                fused = localizer.update(arm.q, r.tau, force=True)
                n_fed += 1
                if _kept(localizer, arm.q, q_kept, fused):
                    end_pts, q_kept = now, arm.q.copy()
                continue
            tau_hat = r.tau
            if k_contact is None and arm.sim.contact_points(arm.id):
                now = contacts(arm)
                if now:
                    k_contact = k
            if r.detected and k_detect is None:
                if k_contact is None:
                    early = True
                else:
                    k_detect = k
                    if at == "detection":
                        pts = contacts(arm)
                        q = arm.q.copy()
                        if not pts or fuse_steps == 0:
                            break
                        localizer.reset()
                        fused = localizer.update(q, tau_hat, force=True)
                        end_pts, q_kept, n_fed = pts, q, 1
        if at == "press" or not pts:
            pts = contacts(arm)
        if at == "press" or k_detect is None or not pts:
            q = arm.q.copy()
    fuse = {}
    if fused is not None:
        localizer.reset()
        end_link, p_end, _, _ = _truth(end_pts)
        fuse = dict(fused_true_link=end_link, fused_samples=int(fused.n_samples),
                    fused_updates=n_fed)
        if fused.localized:
            fuse |= dict(fused_link=fused.best.link,
                         fused_error_m=float(np.linalg.norm(fused.best.point_world - p_end)))
    if not pts:  # the arm's tracking error (model error) kept it off the sphere
        return PressResult(link, "", None, False, np.full(3, np.nan), None, np.inf, 0.0, False,
                           0, -1.0, early)
    true_link, p_true, force, n_links = _truth(pts)
    delay = -1.0 if k_detect is None else (k_detect - k_contact) * sim.timestep * 1e3
    if at == "detection" and k_detect is None:
        return PressResult(link, true_link, None, False, p_true, None, np.inf, force, False,
                           n_links, delay, early)
    est = localizer.localize(q, tau_hat, force=at == "detection")
    if not est.localized:
        return PressResult(link, true_link, None, k_detect is not None, p_true, None, np.inf,
                           force, False, n_links, delay, early)
    err = float(np.linalg.norm(est.best.point_world - p_true))
    inside = est.region.contains(true_link, p_true, tol=0.02)
    return PressResult(link, true_link, est.best.link, k_detect is not None, p_true,
                       est.best.point_world, err, force, inside, n_links, delay, early, **fuse)


def free_motion(robot: str | Path, preset: str, steps: int, rng: np.random.Generator,
                spec=None) -> tuple[int, int]:
    """``(false alarms, steps)``: detections over at least ``steps`` physics steps of the
    robot's task motions (``spec``: its RobotSpec, None for a bare URDF) with no obstacle,
    each after a tare at rest at its start."""
    alarms = done = 0
    with Simulator() as sim:
        arm = Arm(sim, robot, record_link_frames=False)
        sensing = Sensing(arm, preset, FALSE_ALARM, robot=spec)
        while done < steps:
            q0, d, T = (x[0] for x in task_moves(spec, arm.lower, arm.upper, arm.has_limits,
                                                 1, rng))
            arm.reset(q0)
            sensing.reset(int(rng.integers(2**62)))
            for _ in range(sensing.tare_steps):
                sim.step()
                sensing.read()
            for _ in drive_into(arm, q0, q0 + d, float(T[0]), 0.2):
                alarms += bool(sensing.read().detected)
                done += 1
    return alarms, done


def summarize(results: list[PressResult]) -> dict[str, dict[str, float]]:
    """Per touched link: trials, right link % (an undetected trial counts as wrong), median
    and 90th-percentile error (mm) over the detected trials, detected %; and the fused
    estimate at the end of the contact: ``fused_right_link_pct`` (against the link touched
    then; a trial without a fused estimate counts as wrong), ``fused_err_mm_median`` /
    ``_p90`` over the fused trials, ``fused_samples_median`` (samples the estimate fuses)
    and ``fused_steps_median`` (readings fed, one per control step from the detection on).

    Trials that touched several links at once break the single-contact hypothesis the
    localizer tests; they are counted under ``"multi-link"`` and left out of the rest, as are
    presses that never touched the sphere (``"no-contact"``).
    """
    out: dict[str, dict[str, float]] = {}
    multi = [r for r in results if r.links_touched > 1]
    missed = [r for r in results if r.links_touched == 0]
    results = [r for r in results if r.links_touched == 1]
    for link in sorted({r.true_link for r in results}):
        rs = [r for r in results if r.true_link == link]
        ok = [r for r in rs if r.est_link == r.true_link]
        errs = np.array([r.error_m for r in rs if np.isfinite(r.error_m)])
        out[link] = {
            "trials": float(len(rs)),
            "right_link_pct": 100.0 * len(ok) / len(rs),
            "err_mm_median": 1e3 * float(np.median(errs)) if errs.size else float("nan"),
            "err_mm_p90": 1e3 * float(np.quantile(errs, 0.9)) if errs.size else float("nan"),
            "detected_pct": 100.0 * float(np.mean([r.detected for r in rs])),
            "in_region_pct": 100.0 * float(np.mean([r.in_region for r in rs])),
        }
        fused = [r for r in rs if r.fused_updates > 0]
        if not any(r.fused_updates > 0 for r in results):
            continue  # no fusion in this run
        ferr = np.array([r.fused_error_m for r in fused if np.isfinite(r.fused_error_m)])
        out[link] |= {
            "fused_right_link_pct": 100.0 * sum(r.fused_link == r.fused_true_link
                                                for r in fused) / len(rs),
            "fused_err_mm_median": 1e3 * float(np.median(ferr)) if ferr.size else float("nan"),
            "fused_err_mm_p90": 1e3 * float(np.quantile(ferr, 0.9)) if ferr.size
            else float("nan"),
            "fused_samples_median": float(np.median([r.fused_samples for r in fused]))
            if fused else float("nan"),
            "fused_steps_median": float(np.median([r.fused_updates for r in fused]))
            if fused else float("nan"),
        }
    if multi:
        out["multi-link"] = {"trials": float(len(multi))}
    if missed:
        out["no-contact"] = {"trials": float(len(missed))}
    return out


def run(robot: str = "curved", links: tuple[str, ...] | None = None,
        trials: int = 20, seed: int = 0, preset: str = "panda", surface: str = "visual",
        strategy: str | None = None, progress: bool = True,
        free_steps: int = 10_000, fuse_steps: int = 200) -> dict:
    """``trials`` presses per link of ``robot`` (shipped name, robot.yaml or URDF path) on
    ``links`` (None: the robot.yaml's ``bench.e2e_links``) under sensor ``preset``, approached
    at the robot.yaml's ``task.nominal_speed`` (0.4 s approaches without one), localized at
    detection with ``surface`` and ``strategy`` (None: the localizer's default) and fused over
    the rest of the contact, at most ``fuse_steps`` control steps (:func:`press_trial`), and
    ``free_steps`` physics steps of free motion; returns the settings, :func:`summarize`'s
    table under ``"links"``, ``false_alarms_per_10k_steps`` and
    ``detection_delay_ms_median`` (over detected presses)."""
    from tqdm import tqdm

    from touchloc.envs.arm import resolve_urdf
    from touchloc.envs.observer import sensor_spec
    from touchloc.localize import Localizer, RobotModel
    from touchloc.meshes import ROBOTS, load_robot

    sensor_spec(preset)  # an unknown preset fails here, before any simulation
    if int(trials) < 1:
        raise ValueError(f"trials must be at least 1, got {trials}")
    if int(free_steps) < 0:
        raise ValueError(f"free_steps must be >= 0, got {free_steps}")
    if int(fuse_steps) < 0:
        raise ValueError(f"fuse_steps must be >= 0, got {fuse_steps}")
    spec = None
    if robot in ROBOTS or str(robot).endswith((".yaml", ".yml")):
        spec = load_robot(robot)
        urdf, links = spec.urdf, spec.bench.e2e_links if links is None else links
    else:
        urdf = resolve_urdf(robot)
    if not links:
        raise ValueError(f"links are needed for a URDF without a robot.yaml ({robot})")
    speed = spec.task.nominal_speed if spec is not None else None
    with Simulator() as sim:  # the noise model the detector uses, once (it is per robot)
        noise_std = Sensing(Arm(sim, urdf), preset, FALSE_ALARM, robot=spec).noise_std
    model = RobotModel.from_urdf(urdf, surface=surface)
    kw = {"strategy": strategy} if strategy else {}
    loc = Localizer(model, friction=0.5, noise_std=noise_std, false_alarm_rate=FALSE_ALARM,
                    **kw)
    rng = np.random.default_rng(seed)
    results = []
    for link in tqdm(links, desc="links", leave=False, disable=not progress):
        for _ in tqdm(range(int(trials)), desc=link, leave=False, disable=not progress):
            results.append(press_trial(urdf, link, loc, rng, preset=preset, speed=speed,
                                       fuse_steps=int(fuse_steps)))
    alarms, steps = (free_motion(urdf, preset, int(free_steps), rng, spec) if free_steps
                     else (0, 0))
    delays = [r.delay_ms for r in results if r.delay_ms >= 0]
    return {"robot": str(robot), "sensor": preset, "seed": seed, "surface": surface,
            "trials": int(trials), "fuse_steps": int(fuse_steps), "links": summarize(results),
            "noise_std": np.atleast_1d(noise_std).tolist(),
            "false_alarms_per_10k_steps": 1e4 * alarms / steps if steps else float("nan"),
            "free_motion_steps": steps,
            "early_alarm_pct": 100.0 * float(np.mean([r.early for r in results])),
            "detection_delay_ms_median": float(np.median(delays)) if delays else float("nan")}
