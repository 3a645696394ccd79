"""The recovery observation: its fields in order, their (finite) bounds, and the packing.

Fields (``n`` joints, ``K`` localizable bodies) are listed in :mod:`touchloc.envs.recovery`'s
docstring; ``layout`` maps each name to its slice of the flat float32 vector.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium import spaces

from touchloc.envs.arm import Arm

REACH = 4.0  # m, bound of |p_W| on every axis
T_SLACK = 60.0  # s beyond an episode's length that t_detect may count (detection before it)


def field_sizes(n: int, K: int) -> list[tuple[str, int]]:
    """(name, size) of every field, in order, for ``n`` joints and ``K`` bodies."""
    return [("q", n), ("qd", n), ("tau", n), ("detected", 1), ("goal", n), ("t_detect", 1),
            ("link", K), ("p_W", 3), ("n_W", 3), ("force", 1), ("confidence", 1)]


class ObservationLayout:
    """Slices and bounds of the observation of ``arm`` with ``K`` bodies.

    ``t_max`` s bounds ``t_detect`` less ``T_SLACK``; ``force_limit`` N is a tenth of the
    ``force`` field's bound. Joint bounds: the position limits (±4π without), twice the URDF
    velocity limit (20 rad/s without), twice the effort limit (1000 N·m without).
    """

    def __init__(self, arm: Arm, K: int, t_max: float, force_limit: float) -> None:
        n = arm.dof
        self.layout: dict[str, slice] = {}
        i = 0
        for name, size in field_sizes(n, K):
            self.layout[name] = slice(i, i + size)
            i += size
        vlim = np.where(arm.velocity_limit > 0, arm.velocity_limit, np.inf)
        q_lo = np.where(arm.has_limits, arm.lower, -4.0 * np.pi)
        q_hi = np.where(arm.has_limits, arm.upper, 4.0 * np.pi)
        v = np.where(np.isfinite(vlim), 2.0 * vlim, 20.0)
        e = np.where(arm.effort_limit > 0, 2.0 * arm.effort_limit, 1e3)
        t_top = t_max + T_SLACK
        lows = [q_lo, -v, -e, [0.0], q_lo, [0.0], np.zeros(K), -REACH * np.ones(3),
                -np.ones(3), [0.0], [0.0]]
        highs = [q_hi, v, e, [1.0], q_hi, [t_top], np.ones(K), REACH * np.ones(3),
                 np.ones(3), [10.0 * force_limit], [1.0]]
        self.low = np.concatenate(lows).astype(np.float32)
        self.high = np.concatenate(highs).astype(np.float32)

    @property
    def space(self) -> spaces.Box:
        """A new ``Box`` of these bounds."""
        return spaces.Box(self.low, self.high, dtype=np.float32)

    def pack(self, parts: Sequence) -> np.ndarray:
        """The float32 observation of the field values ``parts`` (in field order), clipped
        into the bounds; ``RuntimeError`` naming the fields that are not finite."""
        obs = np.concatenate([np.asarray(p, float).ravel() for p in parts])
        if not np.all(np.isfinite(obs)):
            bad = [k for k, s in self.layout.items() if not np.all(np.isfinite(obs[s]))]
            raise RuntimeError(f"non-finite observation in {bad}: the simulation diverged")
        return np.clip(obs.astype(np.float32), self.low, self.high)
