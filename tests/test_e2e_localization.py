"""End to end on our curved arm: PyBullet collisions, observer + sensor τ̂, localizer."""

from __future__ import annotations

import numpy as np
import pytest

from touchloc.bench.e2e import press_trial, summarize
from touchloc.envs.observer import sensor_spec
from touchloc.localize import Localizer, RobotModel
from touchloc.meshes import urdf_path


@pytest.fixture(scope="module")
def curved_localizer():
    model = RobotModel.from_urdf(urdf_path("curved"), surface="visual")
    return Localizer(model, friction=0.5, noise_std=sensor_spec("v0").noise_std)


def test_collisions_on_distal_links_are_localized(curved_localizer):
    rng = np.random.default_rng(11)
    # the v0 sensing (exact model), localized after a steady press
    results = [press_trial("curved", link, curved_localizer, rng, preset="v0", at="press")
               for link in ("link5", "link6", "link7") for _ in range(3)]
    assert all(r.detected for r in results)
    table = summarize(results)
    # the region covers the truth: the calibrated uncertainty is not decorative
    assert sum(r.in_region for r in results) >= len(results) - 1, table
    # links moved by >= 5 joints: right link and within 2 cm (a link moved by 4 joints, hit
    # when aiming at link5, only has a family of explanations)
    distal = [r for r in results
              if r.true_link in ("link5", "link6", "link7") and r.links_touched == 1]
    assert len(distal) >= 5, table
    assert sum(r.est_link == r.true_link for r in distal) >= len(distal) - 1, table
    assert sum(r.error_m < 0.02 for r in distal) >= len(distal) - 1, table


def test_fusion_over_the_contact_leaves_the_detection_estimate_alone(curved_localizer):
    """The press goes on after the detection and its readings are fused: the estimate at
    detection is the one a run without the fusion gives (same seed), and the fused one is
    scored at the end of the contact on the link touched then, from the readings fed."""
    runs = {n: press_trial("curved", "link7", curved_localizer, np.random.default_rng(5),
                           preset="v0", fuse_steps=n) for n in (0, 40)}
    plain, fused = runs[0], runs[40]
    assert plain.detected and fused.detected
    for field in ("true_link", "est_link", "error_m", "delay_ms", "links_touched"):
        assert getattr(plain, field) == getattr(fused, field), field
    assert plain.fused_updates == 0 and plain.fused_link is None
    assert 1 <= fused.fused_updates <= 40 and fused.fused_samples >= 1
    # a steady press: the contact stays on the link it was detected on
    assert fused.fused_true_link == fused.true_link and fused.fused_link is not None
    assert np.isfinite(fused.fused_error_m)


def test_bench_e2e_reports_the_fused_estimate(tmp_path, capsys):
    from touchloc.cli import main

    out = tmp_path / "e2e.json"
    assert main(["bench", "e2e", "--robot", "curved", "--links", "link7", "--trials", "1",
                 "--free-steps", "0", "--sensor", "v0", "--fuse-steps", "20", "--json",
                 str(out)]) == 0
    import json

    res = json.loads(out.read_text())
    assert res["fuse_steps"] == 20
    row = next(v for k, v in res["links"].items() if "right_link_pct" in v)
    assert {"fused_right_link_pct", "fused_err_mm_median", "fused_samples_median",
            "fused_steps_median"} <= set(row)
    assert 1 <= row["fused_steps_median"] <= 20
    assert "fused over the contact" in capsys.readouterr().out
