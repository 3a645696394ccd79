"""touchloc."""

from gymnasium.envs.registration import register, registry

from touchloc.envs.task import CONFIGS

# id -> robot; every id is its own PyBullet client per instance
_IDS = {
    "touchloc/PlanarArmRecovery-v0": "planar",  # the paper's 3-DoF arm
    "touchloc/CurvedArmRecovery-v0": "curved",  # our 7-DoF curved-link arm
    "touchloc/PandaRecovery-v0": "panda",
}
ENV_IDS: tuple[str, ...] = tuple(_IDS)

for _id, _robot in _IDS.items():
    if _id not in registry:
        register(
            id=_id,
            entry_point="touchloc.envs.recovery:RecoveryEnv",
            kwargs={"robot": _robot},
            max_episode_steps=CONFIGS[_robot].max_episode_steps,
        )

__all__ = ["ENV_IDS"]
