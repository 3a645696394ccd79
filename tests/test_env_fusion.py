"""The recovery envs' ``fusion``: the observation's estimate comes from ``localizer.update``
while the detector fires, the fusion restarts at a new contact and at reset, and the v0/v1
ids keep it off (they stay as they were: tests/test_golden.py)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import touchloc.envs  # noqa: F401  (registers the ids)
from touchloc.cli import main
from touchloc.envs.fusion import QUIET_STEPS, ContactFusion

CHEAP = "touchloc/PlanarArmRecovery-v0"
#: planar v0, seed 3, holding still: link2 stays in contact for 7 control steps while the
#: arm still swings 0.04-0.07 rad per step (the single-shot estimate says link3 at most of them)
PERSISTENT_SEED = 3
PERSISTENT_STEPS = 7


class _Spy:
    """Records the calls made on a localizer from outside it (not those it makes on itself),
    and keeps what ``update`` returned."""

    def __init__(self, loc) -> None:
        self.calls: list[str] = []
        self.updates: list = []
        self._depth = 0
        for name in ("localize", "update", "reset"):
            setattr(loc, name, self._wrap(name, getattr(loc, name)))

    def _wrap(self, name, fn):
        def call(*args, **kwargs):
            if self._depth == 0:
                self.calls.append(name)
            self._depth += 1
            try:
                out = fn(*args, **kwargs)
            finally:
                self._depth -= 1
            if name == "update" and self._depth == 0:
                self.updates.append(out)
            return out
        return call


class _FakeLocalizer:
    def __init__(self) -> None:
        self.calls: list[str] = []

    def update(self, q, tau):
        self.calls.append("update")
        return "estimate"

    def reset(self):
        self.calls.append("reset")


def _hold(env, steps: int) -> list[np.ndarray]:
    obs = []
    for _ in range(steps):
        obs.append(env.step(np.zeros(env.action_space.shape))[0])
    return obs


@pytest.mark.parametrize("env_id", [CHEAP, "touchloc/PlanarArmRecovery-v1"])
def test_v0_and_v1_ids_do_not_fuse_by_default(env_id):
    env = gym.make(env_id)
    try:
        u = env.unwrapped
        assert u.fusion is False and u.contact_fusion is None and not u.robot_info.fusion
        spy = _Spy(u.localizer)
        env.reset(seed=PERSISTENT_SEED)
        assert "update" not in spy.calls and "reset" not in spy.calls
        assert spy.calls.count("localize") >= 1  # the single-shot estimate, as before
    finally:
        env.close()


def test_the_observation_shows_what_update_returned():
    env = gym.make(CHEAP, fusion=True)
    try:
        u = env.unwrapped
        assert u.fusion and u.robot_info.fusion
        spy = _Spy(u.localizer)
        obs, _ = env.reset(seed=PERSISTENT_SEED)
        assert spy.calls == ["reset", "update"]  # a fresh fusion, then the detection's sample
        obs = [obs, *_hold(env, PERSISTENT_STEPS - 1)]
        L = u.layout
        assert all(o[L["detected"]][0] == 1.0 for o in obs)
        assert "localize" not in spy.calls
        assert spy.calls.count("update") == PERSISTENT_STEPS
        # the observation's contact fields are the fused estimate's chosen hypothesis
        assert u.last_estimate is spy.updates[-1]
        h = u.last_hypothesis
        assert h in u.last_estimate.hypotheses
        np.testing.assert_allclose(obs[-1][L["p_W"]], h.point_world, atol=1e-6)
        assert u.bodies[int(np.argmax(obs[-1][L["link"]]))] == u.model.bodies[
            u.model.body_index(h.link)].name
    finally:
        env.close()


def test_the_fusion_restarts_when_the_contact_ends_and_at_reset():
    env = gym.make(CHEAP, fusion=True)
    try:
        u = env.unwrapped
        env.reset(seed=PERSISTENT_SEED)
        spy = _Spy(u.localizer)
        obs = _hold(env, 40)
        detected = [o[u.layout["detected"]][0] == 1.0 for o in obs]
        first = detected.index(False)
        assert not any(detected[first:first + QUIET_STEPS]), "the scenario's contact ends"
        # an update at each detected step; a reset at the QUIET_STEPS-th quiet step in a row
        expected, run = [], 0
        for d in detected:
            run = 0 if d else run + 1
            expected += ["update"] if d else ["reset"] if run == QUIET_STEPS else []
        assert spy.calls == expected
        assert spy.calls[:first + 1] == ["update"] * first + ["reset"]
        env.reset(seed=PERSISTENT_SEED)
        assert spy.calls[-2:] == ["reset", "update"]
    finally:
        env.close()


def test_contact_ends_after_quiet_steps():
    loc = _FakeLocalizer()
    fusion = ContactFusion(loc, quiet_steps=3)
    assert loc.calls == ["reset"]
    out = [fusion.step(None, None, d) for d in (1, 1, 0, 0, 1, 0, 0, 0, 0, 0, 1)]
    assert out == ["estimate", "estimate", None, None, "estimate", None, None, None, None, None,
                   "estimate"]
    # a dip of two quiet steps keeps the contact; three end it, once
    assert loc.calls == ["reset", "update", "update", "update", "reset", "update"]
    with pytest.raises(ValueError, match="quiet_steps"):
        ContactFusion(loc, quiet_steps=0)


def test_the_fused_estimate_grows_on_a_persistent_contact():
    """Needs the localizer's fusion (Localizer.update fusing samples, issue #16): while that
    is not merged, update localizes one sample and this test fails."""
    env = gym.make(CHEAP, fusion=True)
    try:
        u = env.unwrapped
        env.reset(seed=PERSISTENT_SEED)
        assert u.last_estimate.n_samples == 1
        _hold(env, 3)
        assert u.last_estimate.n_samples > 1
        # the next detection after the contact has ended starts afresh
        run, fresh = 0, []
        for _ in range(40):
            obs = _hold(env, 1)[0]
            if obs[u.layout["detected"]][0] == 0.0:
                run += 1
                continue
            if run >= QUIET_STEPS and u.last_estimate is not None:
                fresh.append(u.last_estimate.n_samples)
            run = 0
        assert fresh and fresh[0] == 1, "the scenario should detect again after a pause"
        env.reset(seed=PERSISTENT_SEED)  # so does a new episode
        assert u.last_estimate.n_samples == 1
    finally:
        env.close()


def test_fusion_bad_input(capsys):
    with pytest.raises(ValueError, match="localization='estimate'"):
        gym.make(CHEAP, fusion=True, localization="oracle")
    with pytest.raises(ValueError, match="fusion must be True or False"):
        gym.make(CHEAP, fusion="yes")
    capsys.readouterr()
    assert main(["evaluate", "--env", CHEAP, "--baseline", "retreat_oracle", "--fusion",
                 "--episodes", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--fusion" in err[0] and "oracle" in err[0]


def test_evaluate_runs_a_baseline_on_the_fused_estimate(tmp_path, capsys):
    path = tmp_path / "m.json"
    assert main(["evaluate", "--env", CHEAP, "--baseline", "retreat_localized", "--fusion",
                 "--episodes", "1", "--seed", str(PERSISTENT_SEED), "--no-progress",
                 "--json", str(path)]) == 0
    assert "(localization estimate, fused)" in capsys.readouterr().out
    assert json.loads(path.read_text())["env_kwargs"] == {"localization": "estimate",
                                                          "fusion": True}
