"""Scripted contact scenarios shared by the benchmark and the tests.

``drive_into`` places a sphere on the path that a chosen link sweeps when the arm moves from
``q_start`` to ``q_end``, then yields the steps of a smooth approach and a sustained press.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from touchloc.envs.arm import Arm
from touchloc.envs.obstacles import Obstacle, Sphere, _arm_surfaces, spawn


def smoothstep(s: float) -> float:
    """C¹ ramp from 0 to 1 over s in [0, 1] (zero velocity at both ends)."""
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


def obstacle_on_path(
    arm: Arm,
    link: str | int,
    q_start: np.ndarray,
    q_end: np.ndarray,
    radius: float = 0.03,
    at: float = 0.5,
) -> Obstacle:
    """Spawn a fixed sphere (``radius`` m) that ``link`` reaches about ``at`` of the way from
    ``q_start`` to ``q_end`` (n,) rad; the arm is left at ``q_start``. ``ValueError`` if the
    sphere would not clear the arm at ``q_start``."""
    li = arm.link_index(link)
    mesh_L, _ = _arm_surfaces(arm, "hull")[li]
    q_at = q_start + at * (q_end - q_start)
    arm.reset(q_at + 1e-3 * (q_end - q_start))
    p_ahead = arm.link_frames()
    arm.reset(q_at)
    p_WL, R_WL = arm.link_frames()
    v_W = (R_WL[li] @ mesh_L.vertices.T).T + p_WL[li]
    v_ahead = (p_ahead[1][li] @ mesh_L.vertices.T).T + p_ahead[0][li]
    d_W = (v_ahead - v_W).mean(axis=0)
    d_W /= np.linalg.norm(d_W)  # the link's direction of travel
    # Aim at the middle of the link's leading face, not a corner it would slide off.
    ahead = v_W @ d_W
    front = v_W[ahead > ahead.max() - 0.01]
    centre = v_W.mean(axis=0)
    off_axis = front - centre - np.outer((front - centre) @ d_W, d_W)
    p_front = front[int(np.argmin(np.linalg.norm(off_axis, axis=1)))]
    p_WO = p_front + 0.5 * radius * d_W
    arm.reset(q_start)
    return spawn(arm.sim, Sphere(radius), p_WO, arms=arm)


def drive_into(
    arm: Arm, q_start: np.ndarray, q_end: np.ndarray, approach: float, hold: float
) -> Iterator[int]:
    """Track a smoothstep from ``q_start`` to ``q_end`` over ``approach`` s, then hold
    ``q_end`` for ``hold`` s; yields the step index after each physics step."""
    sim = arm.sim
    n_approach = max(1, round(approach / sim.timestep))
    n_total = n_approach + round(hold / sim.timestep)
    for k in range(n_total):
        s = (k + 1) / n_approach
        arm.set_target(q_start + smoothstep(s) * (q_end - q_start))
        sim.step()
        yield k


def press_scenario(
    arm: Arm, link: int, radius: float = 0.02
) -> tuple[np.ndarray, np.ndarray, Obstacle]:
    """A sphere on the path of ``link`` (PyBullet index) and a press into it: returns
    ``(q_start, q_press, obstacle)``; ``drive_into(arm, q_start, q_press, ...)`` touches it
    and then presses with a steady force (just past the first touch, no torque saturation).
    Tries a few base yaws and elbow bends; ``ValueError`` if none clears the arm."""
    for bend in (0.5, -0.5):
        q0 = arm.home.copy()
        q0[1] += bend
        if arm.dof > 3:
            q0[3] += 0.8
        q0 = np.clip(q0, arm.lower + 0.2, arm.upper - 0.2)  # keep joint-limit forces out
        for yaw in (0.8, -0.8):
            q1 = q0.copy()
            q1[0] += yaw
            for at in (0.7, 0.5, 0.85):
                try:
                    obstacle = obstacle_on_path(arm, link, q0, q1, radius=radius, at=at)
                except ValueError:
                    continue
                return q0, q0 + (at + 0.03) * (q1 - q0), obstacle
    raise ValueError(f"could not place an obstacle on the path of link {arm.link_name(link)}")
