"""The chi-square detector is calibrated: its false-alarm rate is the one asked for."""

from __future__ import annotations

import numpy as np
import pytest

from touchloc.localize.detect import Detector, detect


def test_false_alarm_rate_is_calibrated():
    rng = np.random.default_rng(0)
    sigma = np.array([0.01, 0.02, 0.05, 0.05, 0.1, 0.1, 0.2])
    hits = sum(detect(rng.normal(size=7) * sigma, sigma, false_alarm_rate=0.02)[0]
               for _ in range(20000))
    # binomial(20000, 0.02): mean 400, sd 20
    assert 320 < hits < 480


def test_full_covariance_whitening():
    rng = np.random.default_rng(1)
    B = rng.normal(size=(4, 4))
    cov = B @ B.T + 0.1 * np.eye(4)
    Lc = np.linalg.cholesky(cov)
    stats = [detect(Lc @ rng.normal(size=4), cov)[1] for _ in range(5000)]
    assert abs(np.mean(stats) - 4.0) < 0.2  # chi-square(4) has mean 4


def test_contact_is_detected_and_localizer_agrees(planar_model):
    from touchloc.localize import Localizer

    loc = Localizer(planar_model, noise_std=0.01, strategy="brute-force")
    q = np.array([0.3, -0.5, 0.9])
    quiet = loc.localize(q, np.array([0.004, -0.003, 0.002]))
    assert not quiet.detected and not quiet.localized
    tau = planar_model.torque(q, "link3", *_point_and_force(planar_model, q))
    est = loc.localize(q, tau)
    assert est.detected and est.best.link == "link3"


def _point_and_force(model, q):
    X_WB, _ = model.body_poses(q)
    k = model.body_index("link3")
    R, t = X_WB[k, :3, :3], X_WB[k, :3, 3]
    p_L = np.array([0.6, 0.06, 0.0])  # on face OA of link 3
    n_L = np.array([-0.1, 1.0, 0.0]) / np.hypot(0.1, 1.0)
    return R @ p_L + t, R @ (-2.0 * n_L)


def test_scalar_noise_detector_is_calibrated():
    """The stream detector the env uses (scalar σ: a division, no solve) against the same
    chi-square law: false alarms at the rate asked for, and a clear contact detected."""
    rng = np.random.default_rng(2)
    d = Detector(7, 0.03, false_alarm_rate=0.02)
    hits = sum(d.test(rng.normal(size=7) * 0.03)[0] for _ in range(20000))
    assert 320 < hits < 480
    detected, s = d.test(np.full(7, 0.3))
    assert detected and s == pytest.approx(700.0)
