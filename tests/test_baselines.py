"""Scripted baselines: the detour planner's geometry against an independent numpy check, and
the behaviour that matters — retreating with the localized contact recovers where stopping,
reversing or going home does not."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import touchloc.envs  # noqa: F401
from touchloc.localize.kinematics import forward_kinematics
from touchloc.training.baselines import BASELINES, _path_time, control_points, make_baseline

CURVED = "touchloc/CurvedArmRecovery-v0"


@pytest.fixture(scope="module")
def curved():
    env = gym.make(CURVED, localization="oracle")
    yield env
    env.close()


def _surface_samples(tri: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f = rng.choice(len(tri), n, p=area / area.sum())
    w = rng.dirichlet(np.ones(3), n)
    return np.einsum("nk,nkj->nj", w, tri[f])


def test_control_points_cover_the_surface(curved):
    rl = make_baseline("retreat_oracle", curved.unwrapped.robot_info)
    rng = np.random.default_rng(5)
    for body in rl.model.bodies:
        pts, cover = control_points(body.triangles, 0.02, np.random.default_rng(0))
        assert cover <= 0.03
        S = _surface_samples(body.triangles, 3000, rng)  # other samples than the ones fitted
        d = np.linalg.norm(S[:, None] - pts[None], axis=2).min(axis=1)
        assert np.quantile(d, 0.999) <= cover + 0.005, body.name


def _min_gap(rl, Q: np.ndarray) -> float:
    """Smallest (distance − ball radius − margin − cover) over the path Q, by numpy FK."""
    X = forward_kinematics(rl.chain, Q)[:, rl.roots]  # (C, B, 4, 4)
    W = X[:, :, :3, :3] @ rl.points_T + X[:, :, :3, 3:]  # (C, B, 3, P)
    gap = np.inf
    for p, n, r in rl.balls:
        d = np.linalg.norm(W - (p + r * n)[None, None, :, None], axis=2)  # (C, B, P)
        gap = min(gap, float((d - r - rl.margin - rl.cover[None, :, None]).min()))
    return gap


def _dense(path: list[np.ndarray], step: float = 0.01) -> np.ndarray:
    out = []
    for a, b in zip(path[:-1], path[1:]):
        k = max(2, int(np.ceil(np.abs(b - a).max() / step)))
        out.append(a + np.linspace(0.0, 1.0, k + 1)[:, None] * (b - a))
    return np.vstack(out)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_planned_detour_clears_the_ball_where_the_straight_path_does_not(curved, seed):
    """A ball put on the straight joint-space path: the plan goes around it (checked densely
    with numpy FK, not with the planner's compiled check) and is not absurdly long."""
    info = curved.unwrapped.robot_info
    rl = make_baseline("retreat_oracle", info)
    rl.reset()
    rng = np.random.default_rng(seed)
    lo = np.where(info.has_limits, info.lower + 0.3, -2.0)
    hi = np.where(info.has_limits, info.upper - 0.3, 2.0)
    for _ in range(100):
        a, b = rng.uniform(lo, hi), rng.uniform(lo, hi)
        if np.abs(b - a).max() < 1.2:
            continue
        # a 12 cm ball touching the wrist body half way, on the side it moves to
        mid = 0.5 * (a + b)
        X0 = forward_kinematics(rl.chain, mid)[rl.roots[-2]]
        X1 = forward_kinematics(rl.chain, mid + 1e-3 * (b - a))[rl.roots[-2]]
        v = X1[:3, 3] - X0[:3, 3]
        if np.linalg.norm(v) < 1e-6:
            continue
        n = v / np.linalg.norm(v)
        rl.balls = [(X0[:3, 3] + 0.05 * n, n, 0.12)]
        if _min_gap(rl, a[None]) > 0.02 and _min_gap(rl, b[None]) > 0.02:
            break
    else:
        pytest.skip("no test case drawn")
    assert _min_gap(rl, _dense([a, b])) < 0.0  # the straight path is blocked
    path = [a, *rl._plan(a, b)]
    assert rl.stats["shrink"] == 1.0, rl.stats
    assert np.allclose(path[-1], b)
    # the compiled check samples segments every 0.04 rad: allow what moves in between
    assert _min_gap(rl, _dense(path)) > -0.02
    assert _path_time(path) < 4.0 * np.abs(b - a).max()


def test_path_time_is_max_norm_length():
    P = [np.zeros(3), np.array([1.0, -2.0, 0.5]), np.array([1.0, 0.0, 0.5])]
    assert _path_time(P) == pytest.approx(4.0)


def test_unknown_baseline_is_named(curved):
    with pytest.raises(ValueError, match="unknown baseline 'nope'"):
        make_baseline("nope", curved.unwrapped.robot_info)


def test_localized_retreat_recovers_where_blind_baselines_do_not():
    """Six Curved episodes: retreat_localized (with the estimate) recovers in most, and each
    of stop, reverse and safe_position recovers in none of the same scenarios."""
    seeds = range(1000, 1006)
    wins = {}
    for name in ("retreat_localized", "stop", "reverse", "safe_position"):
        env = gym.make(CURVED, localization=BASELINES[name].localization)
        pol = make_baseline(name, env.unwrapped.robot_info)
        wins[name] = 0
        for s in seeds:
            obs, info = env.reset(seed=s)
            pol.reset(info)
            done = False
            while not done:
                obs, _, term, trunc, info = env.step(pol.act(obs))
                done = term or trunc
            wins[name] += int(info["is_success"])
        env.close()
    assert wins["retreat_localized"] >= 4, wins
    assert wins["stop"] == wins["reverse"] == wins["safe_position"] == 0, wins


def test_plan_without_any_detour_is_empty(curved):
    """Inside a ball too big to leave, no plan exists at any size: the planner says so (and
    then backs off to the start) instead of driving straight at the goal."""
    rl = make_baseline("retreat_oracle", curved.unwrapped.robot_info)
    rl.reset()
    a = np.zeros(rl.robot.dof)
    b = a + 0.5
    rl.balls = [(np.zeros(3), np.array([0.0, 0.0, 1.0]), 10.0)]
    assert rl._plan(a, b) == []


def _settle(track: bool, step: np.ndarray, n: int = 150) -> tuple[float, float]:
    """Final and largest error (rad, max over joints, after the first 20 steps) of the planner
    following a one-point path ``step`` rad (in magnitude) from the planar start, away from
    the goal, with the obstacle removed."""
    env = gym.make("touchloc/PlanarArmRecovery-v0", localization="oracle")
    u = env.unwrapped
    try:
        obs, info = env.reset(seed=3, options={"start": "motion"})
        u.sim.remove_body(u.obstacle.name)
        u.obstacle = None
        pol = make_baseline("retreat_localized", u.robot_info)
        pol.track_reference = track
        pol.reset(info)
        # away from the goal: the way the arm backs off a contact
        target = u.arm.q + np.sign(u.scenario.q_start - u.scenario.q_goal) * step
        pol.mode, pol.path = "follow", [target]
        err = []
        for _ in range(n):
            obs, *_ = env.step(pol.act(obs))
            err.append(float(np.abs(u.arm.q - target).max()))
        return err[-1], max(err[20:])
    finally:
        env.close()


def test_steering_the_reference_settles_where_steering_the_arm_overshoots():
    """The heavy planar arm lags its position reference by up to max_lead: aimed at a via
    point by its own position it swings past and is still off after 3 s; aimed by the
    replayed reference it settles within the goal tolerance."""
    step = np.array([0.5, 0.5, 0.5])
    final_t, _ = _settle(True, step)
    final_a, worst_a = _settle(False, step)
    assert final_t < 0.05
    assert final_a > 0.05 and worst_a > 0.5


def test_hedging_puts_a_ball_near_the_truth_when_the_estimate_is_far():
    """Link 2 of the planar arm has 2 joints: a family of exact ties. Where the observed
    estimate (the first ball) is over 30 cm from the true contact, one of the hedge balls
    behind the other ties is within 12 cm of it in most episodes (here: 40 seeds)."""
    env = gym.make("touchloc/PlanarArmRecovery-v0")
    pol = make_baseline("retreat_localized", env.unwrapped.robot_info)
    assert pol.hedge
    far, near = 0, 0
    try:
        for seed in range(5000, 5040):
            obs, info = env.reset(seed=seed)
            pol.reset(info)
            p_true, link = info["true_point"], info["true_link"]
            done = False
            while not (pol.balls or done):
                obs, _, term, trunc, info = env.step(pol.act(obs))
                done = term or trunc
            if link != "link2" or not pol.balls:
                continue
            d = [float(np.linalg.norm(p - p_true)) for p, _, _ in pol.balls]
            if d[0] > 0.3:
                far += 1
                near += min(d) < 0.12
    finally:
        env.close()
    assert far >= 3 and near >= 2 * far / 3, (far, near)
