"""Recovery reward: one dataclass of weights, one function, every term reported.

All terms are per control step. Signs: positive is good. Units of the raw quantities are SI
(N, m, m/s, rad); each weight turns one of them into reward units.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

TERMS = ("force", "clearance", "retreat", "progress", "recontact", "success", "damage")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the recovery reward (defaults used by every registered id).

    - ``force``: per N of peak contact force during the step (penalty).
    - ``clearance``: per m of gain in clearance (python-fcl distance between the true link
      surfaces and the obstacle), counted only while the clearance is below
      ``clearance_cap`` m — far away, more distance is worth nothing.
    - ``retreat``: per m/s of the *estimated* contact point's velocity against the estimated
      outward normal (``-n̂ · v_C``), while the detector fires; clipped to ±``retreat_cap``.
    - ``progress``: per rad of reduction of ``||q - q_goal||`` once out of contact.
    - ``recontact``: per new contact after a separation (penalty).
    - ``success``: bonus on reaching the goal out of contact without damage.
    - ``damage``: on termination by force or joint limit (penalty).
    """

    force: float = 0.01
    clearance: float = 20.0
    clearance_cap: float = 0.10
    retreat: float = 5.0
    retreat_cap: float = 0.3
    progress: float = 1.0
    recontact: float = 2.0
    success: float = 10.0
    damage: float = 10.0

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def reward_terms(
    w: RewardWeights,
    peak_force: float,
    clearance_before: float,
    clearance_after: float,
    retreat_speed: float,
    progress: float,
    recontact: bool,
    success: bool,
    damage: bool,
) -> dict[str, float]:
    """Each weighted term of one step's reward (their sum is the reward).

    ``peak_force`` N; clearances m; ``retreat_speed`` m/s (``-n̂ · v_C``, 0 when there is no
    estimate or no detection); ``progress`` rad (decrease of the distance to the goal, 0 while
    in contact).
    """
    c0 = min(clearance_before, w.clearance_cap)
    c1 = min(clearance_after, w.clearance_cap)
    return {
        "force": -w.force * float(peak_force),
        "clearance": w.clearance * float(c1 - c0),
        "retreat": w.retreat * float(np.clip(retreat_speed, -w.retreat_cap, w.retreat_cap)),
        "progress": w.progress * float(progress),
        "recontact": -w.recontact * float(recontact),
        "success": w.success * float(success),
        "damage": -w.damage * float(damage),
    }


def retreat_weights(clearance: float) -> RewardWeights:
    """The retreat task's weights: :class:`RewardWeights`' force, clearance, re-contact,
    success and damage, the clearance counted up to the task's ``clearance`` m; no
    ``retreat`` term (it reads the env's contact estimate, so the reward would differ between
    localization modes) and no ``progress`` (there is no goal to approach)."""
    return RewardWeights(clearance_cap=float(clearance), retreat=0.0, progress=0.0)
