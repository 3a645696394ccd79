"""touchloc's Gymnasium envs: one id per shipped robot (its robot.yaml's ``env_id``) and
``touchloc/Recovery-v0``, which takes ``robot=`` (a shipped name or the path of a robot.yaml)."""

from gymnasium.envs.registration import register, registry

from touchloc.meshes import ROBOTS, load_robot

#: the shipped robots' ids; every id is its own PyBullet client per instance
ENV_IDS: tuple[str, ...] = tuple(
    load_robot(r).env_id for r in ROBOTS if load_robot(r).env_id is not None
)
#: the id that takes any robot: ``gym.make(GENERIC_ID, robot="path/to/robot.yaml")``
GENERIC_ID = "touchloc/Recovery-v0"

for _robot in ROBOTS:
    _spec = load_robot(_robot)
    if _spec.env_id is not None and _spec.env_id not in registry:
        register(
            id=_spec.env_id,
            entry_point="touchloc.envs.recovery:RecoveryEnv",
            kwargs={"robot": _robot},
            max_episode_steps=_spec.task.max_episode_steps,
        )
if GENERIC_ID not in registry:
    # the robot.yaml's task.max_episode_steps is applied by the entry point
    register(id=GENERIC_ID, entry_point="touchloc.envs.recovery:make_recovery")

__all__ = ["ENV_IDS", "GENERIC_ID"]
