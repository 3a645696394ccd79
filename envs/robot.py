"""The robot of a recovery env: the arm, its computed-torque controller, and the velocity
interface an agent drives.

An action is a joint-velocity target, a fraction of ``max_speed`` (rad/s per joint, at most half
the URDF velocity limit), integrated into a position reference that the controller tracks
every substep. The reference never leads the arm by more than ``max_lead`` rad (a
following-error limit, as on real velocity interfaces), so pushing into an obstacle builds
force quickly but not without bound.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from touchloc.envs.arm import Arm
from touchloc.envs.sim import Simulator

MAX_LEAD = 0.2  # rad, reference ahead of the arm at most


class Robot:
    """``robot`` (a shipped name or a URDF path) in ``sim``; ``max_speed`` rad/s at
    ``|action| = 1`` (capped at half each joint's velocity limit); one action lasts
    ``control_dt`` s."""

    def __init__(self, sim: Simulator, robot: str | Path, max_speed: float, control_dt: float,
                 max_lead: float = MAX_LEAD) -> None:
        self.sim = sim
        self.arm = Arm(sim, robot, record_link_frames=False)
        arm = self.arm
        vlim = np.where(arm.velocity_limit > 0, arm.velocity_limit, np.inf)
        self.max_speed = np.minimum(max_speed, 0.5 * vlim)
        self.max_lead = float(max_lead)
        self.control_dt = float(control_dt)
        self.n_sub = int(round(control_dt / sim.timestep))
        self._lo = np.where(arm.has_limits, arm.lower, -np.inf)
        self._hi = np.where(arm.has_limits, arm.upper, np.inf)
        self.q_ref = arm.q

    def reset(self, q: np.ndarray) -> None:
        """Teleport to ``q`` (n,) rad at rest, hold it, and put the reference there."""
        self.arm.reset(q)
        self.q_ref = np.asarray(q, float).copy()

    def track(self, q_d: np.ndarray, qd_d: np.ndarray | None = None) -> None:
        """Track ``q_d`` (n,) rad, ``qd_d`` (n,) rad/s from the next substep on."""
        self.arm.set_target(q_d, qd_d)

    def follow_from_here(self) -> None:
        """Restart the position reference at the arm's current configuration."""
        self.q_ref = self.arm.q

    def command(self, action: np.ndarray) -> None:
        """Start one control period of ``action`` (n,) in [-1, 1]: the reference, first pulled
        within ``max_lead`` of the arm, ramps at ``action · max_speed`` for ``control_dt``."""
        qd_cmd = action * self.max_speed
        q = self.arm.q
        self.q_ref = np.clip(self.q_ref, q - self.max_lead, q + self.max_lead)
        self.arm.set_target(self.q_ref, qd_cmd, ramp=True)
        self.q_ref = np.clip(self.q_ref + self.n_sub * self.sim.timestep * qd_cmd,
                             self._lo, self._hi)
