"""What the robot feels: the momentum observer, the joint-torque sensor and the contact test,
read once per physics substep.

The observer estimates τ_d from the arm's state and commanded torque, the sensor model turns it
into the reading τ̂ (noise, bias, lag, quantization, tare), and the chi-square test of
:class:`touchloc.localize.detect.Detector` decides whether τ̂ is a contact.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from touchloc.envs.arm import Arm
from touchloc.envs.observer import MomentumObserver, SensorSpec, TorqueSensor
from touchloc.localize.detect import Detector


class Reading(NamedTuple):
    """One substep's sensing: ``tau`` (n,) N·m, the sensed disturbance torque τ̂;
    ``statistic`` its whitened squared norm; ``detected`` whether it exceeds the threshold."""

    tau: np.ndarray
    statistic: float
    detected: bool


class Sensing:
    """Observer + torque sensor (preset ``sensor``) + detector at ``false_alarm_rate`` per test.

    ``reset(seed)`` after the arm was teleported (new episode: a new sensor bias, a new tare);
    ``read()`` after every physics substep.
    """

    def __init__(self, arm: Arm, sensor: str | SensorSpec = "panda",
                 false_alarm_rate: float = 1e-6) -> None:
        self.arm = arm
        self.sensor = TorqueSensor(arm.dof, sensor, dt=arm.sim.timestep)
        self.observer = MomentumObserver(arm)
        self.detector = Detector(arm.dof, self.sensor.noise_std, false_alarm_rate)

    @property
    def noise_std(self) -> float:
        """N·m per joint that detection and localization assume."""
        return self.sensor.noise_std

    @property
    def threshold(self) -> float:
        """The detector's chi-square threshold."""
        return self.detector.threshold

    @property
    def tare_steps(self) -> int:
        """Substeps at rest the sensor averages for its tare after ``reset``."""
        return self.sensor.spec.tare_steps

    def reset(self, seed: int) -> None:
        """New episode from the arm's current state; ``seed`` draws the sensor's errors."""
        self.observer.reset()
        self.sensor.reset(rng=seed)

    def read(self) -> Reading:
        """The reading of the physics substep just taken."""
        tau = self.sensor.read(self.observer.update())
        detected, s = self.detector.test(tau)
        return Reading(tau, s, detected)
