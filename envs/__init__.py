"""touchloc's Gymnasium envs: per shipped robot (its robot.yaml's ``env_id``) the v1
benchmark ``<env_id>-v1``, the ideal-sensing variant ``<env_id>-v0`` and the short-horizon
retreat task on v1's rules (``RETREAT_IDS``: ``touchloc/PandaRetreat-v1`` for
``touchloc/PandaRecovery``; :class:`~touchloc.envs.task.RetreatTask`); and
``touchloc/Recovery-v1`` / ``-v0`` / ``touchloc/Retreat-v1``, which take ``robot=`` (a shipped
name or the path of a robot.yaml).

v1 (:mod:`touchloc.envs.recovery`, ``version=1``): the robot's realistic sensor preset with
model error, compliant obstacles whose impact counts, settled success, re-contacts and damage
judged at every physics step, stratified target links, a floor. v0 (``version=0``): the
original rules with the ``v0`` sensor preset (the exact model), kept so results stay
reproducible.

Fusion: ``gym.make("<id>-v1", fusion=True)`` (any id, ``localization="estimate"``) makes the
observation's contact fields the fused estimate of the current contact (every sample of it
since the detector started firing, :meth:`~touchloc.localize.Localizer.update`) instead of
the single-shot estimate of each control step (:mod:`touchloc.envs.fusion`). It is off by
default in v0 and v1, so their ids behave as before; no id turns it on: a new env version
would also take the localizer's current index (the v0 and v1 ids pin index version 3).
"""

from gymnasium.envs.registration import register, registry

from touchloc.meshes import ROBOTS, load_robot
from touchloc.meshes.benchmark import benchmark_rules

#: the sensor preset of the v0 ids
V0_SENSOR = "v0"
_NAMES = tuple(load_robot(r).env_id for r in ROBOTS if load_robot(r).env_id is not None)
#: the v1 benchmark's ids, one per shipped robot
V1_IDS: tuple[str, ...] = tuple(f"{n}-v1" for n in _NAMES)
#: the ideal-sensing v0 ids
V0_IDS: tuple[str, ...] = tuple(f"{n}-v0" for n in _NAMES)
#: every shipped recovery id (v1 first); every id is its own PyBullet client per instance
ENV_IDS: tuple[str, ...] = V1_IDS + V0_IDS


def retreat_id(env_id: str) -> str:
    """The retreat task's id of a robot's ``env_id`` (``touchloc/PandaRecovery`` →
    ``touchloc/PandaRetreat-v1``)."""
    return f"{env_id.removesuffix('Recovery')}Retreat-v1"


#: the retreat task's ids, one per shipped robot
RETREAT_IDS: tuple[str, ...] = tuple(retreat_id(n) for n in _NAMES)
#: the ids that take any robot: ``gym.make(GENERIC_ID, robot="path/to/robot.yaml")``
GENERIC_ID = "touchloc/Recovery-v1"
GENERIC_V0_ID = "touchloc/Recovery-v0"
GENERIC_RETREAT_ID = "touchloc/Retreat-v1"

for _robot in ROBOTS:
    _spec = load_robot(_robot)
    if _spec.env_id is None:
        continue
    for _version, _kwargs in ((0, {"sensor": V0_SENSOR}), (1, {})):
        _id = f"{_spec.env_id}-v{_version}"
        if _id not in registry:
            register(
                id=_id,
                entry_point="touchloc.envs.recovery:RecoveryEnv",
                kwargs={"robot": _robot, "version": _version, **_kwargs},
                max_episode_steps=_spec.task.max_episode_steps,
            )
    _id = retreat_id(_spec.env_id)
    if _id not in registry:
        register(id=_id, entry_point="touchloc.envs.recovery:RecoveryEnv",
                 kwargs={"robot": _robot, "version": 1, "task": "retreat"},
                 max_episode_steps=benchmark_rules().retreat.max_episode_steps)
# the robot.yaml's task.max_episode_steps is applied by the entry point
if GENERIC_ID not in registry:
    register(id=GENERIC_ID, entry_point="touchloc.envs.recovery:make_recovery",
             kwargs={"version": 1})
if GENERIC_RETREAT_ID not in registry:
    register(id=GENERIC_RETREAT_ID, entry_point="touchloc.envs.recovery:make_recovery",
             kwargs={"version": 1, "task": "retreat"})
if GENERIC_V0_ID not in registry:
    register(id=GENERIC_V0_ID, entry_point="touchloc.envs.recovery:make_recovery",
             kwargs={"version": 0, "sensor": V0_SENSOR})

__all__ = ["ENV_IDS", "GENERIC_ID", "GENERIC_RETREAT_ID", "GENERIC_V0_ID", "RETREAT_IDS",
           "V0_IDS", "V0_SENSOR", "V1_IDS", "retreat_id"]
