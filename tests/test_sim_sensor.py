"""The joint-torque sensor model, and the point Jacobian against finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from test_sim_support import arm_urdfs  # noqa: F401  (fixture)

from touchloc.envs.arm import Arm
from touchloc.envs.observer import PRESETS, SensorSpec, TorqueSensor
from touchloc.envs.sim import Simulator


def _readings(sensor: TorqueSensor, tau: np.ndarray, n: int) -> np.ndarray:
    return np.array([sensor.read(tau) for _ in range(n)])


def test_ideal_sensor_is_exact() -> None:
    s = TorqueSensor(3, "ideal", rng=0)
    tau = np.array([0.1, -2.0, 3.0])
    np.testing.assert_array_equal(_readings(s, tau, 5), np.tile(tau, (5, 1)))


def test_panda_noise_bias_and_tare() -> None:
    s = TorqueSensor(7, "panda", rng=np.random.default_rng(0))
    tau = np.linspace(-1.0, 1.0, 7)
    raw = _readings(s, np.zeros(7), s.spec.tare_steps)  # tare at zero load: sees the bias
    assert np.abs(raw.mean(0)).max() > 0.05
    tared = _readings(s, tau, 20_050)[50:]  # after the lag settles
    assert tared.std(0) == pytest.approx(np.full(7, 0.005), rel=0.05)
    assert np.abs(tared.mean(0) - tau).max() < 4 * 0.005 / np.sqrt(s.spec.tare_steps)
    biases = np.array([TorqueSensor(7, "panda", rng=i).bias for i in range(300)])
    assert biases.std() == pytest.approx(0.15, rel=0.1)


def test_seeded_and_reproducible() -> None:
    a = _readings(TorqueSensor(7, "panda", rng=5), np.zeros(7), 200)
    b = _readings(TorqueSensor(7, "panda", rng=5), np.zeros(7), 200)
    c = _readings(TorqueSensor(7, "panda", rng=6), np.zeros(7), 200)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_lag_and_quantization() -> None:
    s = TorqueSensor(1, SensorSpec(lag=0.01, quantum=0.001), rng=0, dt=1e-3)
    s.read(np.zeros(1))
    y = _readings(s, np.ones(1), 10)[:, 0]
    assert y[-1] == pytest.approx(1 - np.exp(-1), abs=1e-3)  # one time constant: 63 %
    assert np.allclose(np.round(y / 0.001) * 0.001, y)


def test_noise_std_of_presets() -> None:
    panda = PRESETS["panda"]
    rms = np.sqrt(0.005**2 * (1 + 1 / panda.tare_steps) + panda.quantum**2 / 12)
    assert panda.noise_std == pytest.approx(2 * rms)
    assert PRESETS["ideal"].noise_std == pytest.approx(1e-3)
    untared = SensorSpec(noise_rms=0.005, bias_std=0.15)
    assert untared.noise_std > 2 * 0.15  # without a tare the bias must be covered


def test_point_jacobian_matches_finite_differences(arm_urdfs) -> None:  # noqa: F811
    # The shipped Panda has rotated principal inertia axes, where calculateJacobian fails.
    with Simulator() as sim:
        for robot in ("panda", "kuka"):
            arm = Arm(sim, arm_urdfs[robot], name=robot)
            q = arm.home + 0.3
            p_LP = np.array([0.05, 0.1, -0.02])
            link = 5

            def p_WP(qq: np.ndarray, arm: Arm = arm, link: int = link, p_LP=p_LP) -> np.ndarray:
                arm.reset(qq)
                p_WL, R_WL = arm.link_frames()
                return p_WL[link] + R_WL[link] @ p_LP

            eps = 1e-3  # PyBullet's link states are float32-precise (~1e-7 m)
            J_fd = np.stack(
                [(p_WP(q + eps * e) - p_WP(q - eps * e)) / (2 * eps) for e in np.eye(arm.dof)], 1
            )
            arm.reset(q)
            np.testing.assert_allclose(arm.point_jacobian(link, p_LP), J_fd, atol=5e-4)
            assert not np.any(arm.point_jacobian(link, p_LP)[:, link + 1 :])
