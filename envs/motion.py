"""Free random motion: smooth random joint targets inside the joint limits."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from touchloc.envs.arm import Arm
from touchloc.envs.scenarios import smoothstep


def random_motion(
    arm: Arm, n_steps: int, rng: np.random.Generator, segment: float = 0.5, reach: float = 0.6
) -> Iterator[int]:
    """Track smoothstep segments (``segment`` s each) between random waypoints drawn in the
    middle ``reach`` fraction of each joint's range; yields the step index after each step."""
    lo = np.where(arm.has_limits, arm.lower, -np.pi)
    hi = np.where(arm.has_limits, arm.upper, np.pi)
    mid, half = 0.5 * (lo + hi), 0.5 * reach * (hi - lo)
    n_seg = max(1, round(segment / arm.sim.timestep))
    start = arm.q
    goal = rng.uniform(mid - half, mid + half)
    for k in range(n_steps):
        j = k % n_seg
        if j == 0 and k > 0:
            start, goal = goal, rng.uniform(mid - half, mid + half)
        arm.set_target(start + smoothstep((j + 1) / n_seg) * (goal - start))
        arm.sim.step()
        yield k
