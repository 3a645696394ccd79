"""The recovery reward's terms on hand-made inputs: each one's sign, size, cap and switch."""

from __future__ import annotations

import pytest

from touchloc.envs.reward import TERMS, RewardWeights, reward_terms

W = RewardWeights()
# a step that earns nothing: no force, no clearance change, no retreat, no progress, no events
NEUTRAL = dict(peak_force=0.0, clearance_before=0.05, clearance_after=0.05, retreat_speed=0.0,
               progress=0.0, recontact=False, success=False, damage=False)


def terms(**changes) -> dict[str, float]:
    return reward_terms(W, **{**NEUTRAL, **changes})


def only(t: dict[str, float], name: str) -> float:
    """The one non-zero term's value (every other term must be exactly 0)."""
    assert set(t) == set(TERMS)
    assert all(v == 0.0 for k, v in t.items() if k != name), t
    return t[name]


def test_neutral_step_earns_nothing():
    assert terms() == dict.fromkeys(TERMS, 0.0)


def test_force_is_a_penalty_per_newton():
    assert only(terms(peak_force=100.0), "force") == pytest.approx(-100.0 * W.force)
    assert only(terms(peak_force=200.0), "force") == pytest.approx(2 * terms(peak_force=100.0)
                                                                   ["force"])


def test_clearance_rewards_gain_below_the_cap_only():
    gain = only(terms(clearance_before=0.02, clearance_after=0.05), "clearance")
    assert gain == pytest.approx(W.clearance * 0.03) and gain > 0
    loss = only(terms(clearance_before=0.05, clearance_after=0.02), "clearance")
    assert loss == pytest.approx(-gain)
    # crossing the cap counts up to the cap; beyond it more distance is worth nothing
    assert only(terms(clearance_before=0.05, clearance_after=0.5), "clearance") == pytest.approx(
        W.clearance * (W.clearance_cap - 0.05))
    far = terms(clearance_before=0.2, clearance_after=0.9)
    assert far == dict.fromkeys(TERMS, 0.0)


def test_retreat_is_signed_and_clipped():
    assert only(terms(retreat_speed=0.1), "retreat") == pytest.approx(W.retreat * 0.1)
    assert only(terms(retreat_speed=-0.1), "retreat") == pytest.approx(-W.retreat * 0.1)
    assert only(terms(retreat_speed=5.0), "retreat") == pytest.approx(W.retreat * W.retreat_cap)
    assert only(terms(retreat_speed=-5.0), "retreat") == pytest.approx(-W.retreat * W.retreat_cap)


def test_progress_toward_the_goal_is_rewarded_per_radian():
    assert only(terms(progress=0.25), "progress") == pytest.approx(0.25 * W.progress)
    assert only(terms(progress=-0.25), "progress") == pytest.approx(-0.25 * W.progress)


def test_events_recontact_success_damage():
    assert only(terms(recontact=True), "recontact") == -W.recontact < 0
    assert only(terms(success=True), "success") == W.success > 0
    assert only(terms(damage=True), "damage") == -W.damage < 0


def test_weights_scale_their_own_term():
    w = RewardWeights(force=1.0, clearance=0.0, retreat=0.0, progress=3.0, recontact=0.0,
                      success=7.0, damage=0.0)
    t = reward_terms(w, 2.0, 0.0, 0.05, 0.2, 0.5, True, True, True)
    assert t == {"force": -2.0, "clearance": 0.0, "retreat": 0.0, "progress": 1.5,
                 "recontact": -0.0, "success": 7.0, "damage": -0.0}
    assert RewardWeights().as_dict()["success"] == W.success
