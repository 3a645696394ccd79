"""Residual policy learning: a learned correction on top of a scripted recovery.

PPO from scratch never finds a multi-second detour, and cloning the planner fails too: its
plan is a random, stateful search, not a function of the observation. Residual learning
(Silver et al. 2018, *Residual Policy Learning*; Johannink et al. 2019, *Residual
Reinforcement Learning for Robot Control*) keeps the planner in the loop and learns what to add
to its action:

    a = clip(a_base + scale · clip(a_policy, -1, 1), -1, 1)

``a_base`` is what a baseline of :mod:`touchloc.training.baselines` (default
``retreat_localized``) commands for the current observation; the policy sees the observation
with ``a_base`` appended. A zero residual is the baseline, so training starts from it, and a
``localization="none"`` run has a base that never learns where it was hit: the ablation keeps
its meaning.

:class:`Residual` is the composition; :class:`ResidualWrapper` applies it to an env for
training (a zoo-style ``env_wrapper``), and :class:`~touchloc.training.policy.SB3Policy` applies
the same object when it acts on raw observations, so training and evaluation cannot differ.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from touchloc.envs.recovery import RobotInfo


class Residual:
    """Base action plus a scaled learned residual, for one robot.

    ``base``: a baseline name; ``scale``: the residual's authority (fraction of the speed
    limit at ``|a_policy| = 1``); ``base_kwargs``: passed to the baseline's constructor.
    """

    def __init__(self, robot: RobotInfo, base: str = "retreat_localized", scale: float = 0.5,
                 base_kwargs: dict[str, Any] | None = None) -> None:
        from touchloc.training.baselines import BASELINES

        if base not in BASELINES:
            raise ValueError(f"unknown residual base {base!r}; baselines are {sorted(BASELINES)}")
        scale = float(scale)
        if not (np.isfinite(scale) and scale > 0.0):
            raise ValueError(f"residual scale must be a positive number, got {scale!r}")
        self.robot = robot
        self.base_name = base
        self.scale = scale
        self.base = BASELINES[base](robot, **(base_kwargs or {}))
        self.a_base = np.zeros(robot.dof, np.float32)

    def reset(self, info: dict[str, Any] | None = None) -> None:
        self.base.reset(info)
        self.a_base = np.zeros(self.robot.dof, np.float32)

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """The policy's observation (D + n,): ``obs`` and the base's action for it. Call once
        per env observation: the base is stateful (it plans, then follows its plan)."""
        self.a_base = np.asarray(self.base.act(obs), np.float32)
        return np.concatenate([np.asarray(obs, np.float32), self.a_base])

    def action(self, residual: np.ndarray) -> np.ndarray:
        """The env action (n,) in [-1, 1] for the policy's ``residual`` (n,)."""
        r = np.clip(np.asarray(residual, np.float32), -1.0, 1.0)
        a = np.clip(self.a_base + self.scale * r, -1.0, 1.0).astype(np.float32)
        self.base.sent(a)  # a base that replays the env's reference must integrate this
        return a

    @staticmethod
    def extra_dims(action_dim: int) -> int:
        """Entries this adapter appends to the env's observation."""
        return int(action_dim)

    @staticmethod
    def extend_space(space: spaces.Box, dof: int) -> spaces.Box:
        """The observation space with the base action's [-1, 1]ⁿ appended."""
        low = np.concatenate([space.low, -np.ones(dof)]).astype(np.float32)
        high = np.concatenate([space.high, np.ones(dof)]).astype(np.float32)
        return spaces.Box(low, high, dtype=np.float32)


class ResidualWrapper(gym.Wrapper):
    """A recovery env whose action is a residual on a scripted baseline (see module doc)."""

    def __init__(self, env: gym.Env, base: str = "retreat_localized", scale: float = 0.5,
                 base_kwargs: dict[str, Any] | None = None) -> None:
        super().__init__(env)
        robot = getattr(env.unwrapped, "robot_info", None)
        if robot is None:
            raise TypeError(f"ResidualWrapper needs a touchloc recovery env, got {env!r}")
        self.residual = Residual(robot, base, scale, base_kwargs)
        self.observation_space = Residual.extend_space(env.observation_space, robot.dof)
        self.action_space = spaces.Box(-1.0, 1.0, (robot.dof,), dtype=np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.residual.reset(info)
        return self.residual.observe(obs), info

    def step(self, action: np.ndarray):
        a = self.residual.action(action)
        obs, reward, terminated, truncated, info = self.env.step(a)
        info["base_action"] = self.residual.a_base.copy()
        info["action"] = a
        return self.residual.observe(obs), reward, terminated, truncated, info


#: wrappers a saved policy can re-create around raw observations (SB3Policy), by import path
ADAPTERS = {
    "touchloc.training.residual.ResidualWrapper": Residual,
}
