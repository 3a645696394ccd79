"""Estimate and Region: one meaning per number (best, confidence, len(region))."""

from __future__ import annotations

import numpy as np
import pytest

from touchloc.localize import Localizer, NotDetected, RobotModel, sample_contact
from touchloc.meshes import urdf_path


@pytest.fixture(scope="module")
def locs():
    model = RobotModel.from_urdf(urdf_path("panda"), surface="collision")
    return model, Localizer(model), Localizer(model, strategy="brute-force")


def test_best_of_a_quiet_estimate_raises_a_clear_error(locs):
    model, H, _ = locs
    est = H.localize(np.zeros(model.n_joints), np.zeros(model.n_joints))
    assert not est.detected and not est.localized and est.hypotheses == []
    with pytest.raises(NotDetected, match="nothing detected.*force=True"):
        _ = est.best.link
    forced = H.localize(np.zeros(model.n_joints), np.full(model.n_joints, 1e-3), force=True)
    assert not forced.detected and forced.localized and forced.best is forced.hypotheses[0]


def test_len_region_counts_the_rows_of_its_array(locs):
    model, H, B = locs
    rng = np.random.default_rng(8)
    seen_unlisted = False
    for _ in range(6):
        c = sample_contact(model, rng)
        for loc in (H, B):
            reg = loc.localize(c.q, c.tau, force=True).region
            assert len(reg) == np.asarray(reg).shape[0] == len(reg.links) == len(reg.faces)
            assert reg.count >= int((reg.sizes == 1).sum())  # certified faces, listed or not
            seen_unlisted |= reg.count > len(reg)
    assert seen_unlisted  # the cases where the two used to disagree are covered


def test_confidence_is_the_link_share_within_its_bounds(locs):
    """Brute force weighs every face: its confidence is the exact share, its bounds meet.
    The hierarchical search's confidence and brute force's share lie within its bounds."""
    model, H, B = locs
    rng = np.random.default_rng(9)
    for _ in range(8):
        c = sample_contact(model, rng)
        eh = H.localize(c.q, c.tau, force=True)
        eb = B.localize(c.q, c.tau, force=True)
        link = eb.best.link
        assert eh.best.link == link
        lo_b, hi_b = eb.link_share(link)
        assert lo_b == pytest.approx(hi_b) == pytest.approx(eb.best.confidence)
        lo, hi = eh.link_share(link)
        assert lo - 1e-9 <= eb.best.confidence <= hi + 1e-9
        assert lo - 1e-9 <= eh.best.confidence <= hi + 1e-9
