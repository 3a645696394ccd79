"""touchloc.envs: PyBullet simulation of arms that feel contacts.

Modules: ``sim`` (Simulator), ``arm`` (Arm), ``contacts`` (ground truth), ``observer``
(momentum observer, exact estimator, sensor model), ``obstacles`` (fcl-checked spawning),
``scenarios`` / ``motion`` (scripted presses and free random motion), ``bench_sim``.
"""

from touchloc.envs.arm import Arm
from touchloc.envs.contacts import Contact, contact_torque, contacts, dynamics_residual
from touchloc.envs.observer import (
    PRESETS,
    ExactEstimator,
    MomentumObserver,
    SensorSpec,
    TorqueSensor,
)
from touchloc.envs.sim import Simulator

__all__ = [
    "PRESETS",
    "Arm",
    "Contact",
    "ExactEstimator",
    "MomentumObserver",
    "SensorSpec",
    "Simulator",
    "TorqueSensor",
    "contact_torque",
    "contacts",
    "dynamics_residual",
]
