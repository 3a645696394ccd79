"""Detection with the momentum observer and the sensor model: false alarms and latency."""

from __future__ import annotations

import numpy as np
from test_sim_support import arm_urdfs, contact_scenario  # noqa: F401  (fixture)

from touchloc.envs.arm import Arm
from touchloc.envs.contacts import contacts
from touchloc.envs.motion import random_motion
from touchloc.envs.observer import MomentumObserver, TorqueSensor
from touchloc.envs.scenarios import drive_into
from touchloc.envs.sim import Simulator
from touchloc.localize.detect import detect


def test_few_false_alarms_in_free_random_motion(arm_urdfs) -> None:  # noqa: F811
    with Simulator() as sim:
        arm = Arm(sim, arm_urdfs["panda"])
        observer = MomentumObserver(arm)
        sensor = TorqueSensor(arm.dof, "panda", rng=np.random.default_rng(1), dt=sim.timestep)
        while not sensor.ready:  # tare at rest at episode start, as a real robot does
            sim.step()
            sensor.read(observer.update())
        alarms, stats = 0, []
        motion = random_motion(arm, 10_000, np.random.default_rng(2), segment=1.0, reach=0.5)
        for _ in motion:
            assert not contacts(arm)
            detected, stat, _ = detect(sensor.read(observer.update()), sensor.noise_std)
            alarms += detected
            stats.append(stat)
        assert alarms < 10
        # Not vacuous: the statistic is what the noise model predicts (χ²₇ / margin²).
        expect = arm.dof * (sensor.spec.reading_rms / sensor.noise_std) ** 2
        assert np.mean(stats) == np.clip(np.mean(stats), 0.8 * expect, 1.25 * expect)


def test_collisions_detected_within_10ms(arm_urdfs) -> None:  # noqa: F811
    with Simulator() as sim:
        arm = Arm(sim, arm_urdfs["panda"])
        rng = np.random.default_rng(3)
        for link in (2, 4, 6):
            q0, q1, obstacle = contact_scenario(arm, link)
            observer = MomentumObserver(arm)
            sensor = TorqueSensor(arm.dof, "panda", rng=rng, dt=sim.timestep)
            while not sensor.ready:
                sim.step()
                sensor.read(observer.update())
            onset = detected_at = None
            for k in drive_into(arm, q0, q1, 0.5, 0.05):
                hit, _, _ = detect(sensor.read(observer.update()), sensor.noise_std)
                if onset is None and contacts(arm):
                    onset = k
                if hit and detected_at is None:
                    detected_at = k
                    assert onset is not None, "alarm before any contact"
            sim.remove_body(obstacle.name)
            assert onset is not None and detected_at is not None
            assert (detected_at - onset) * sim.timestep <= 0.010, (link, detected_at - onset)
