"""Robots for the simulation tests: the two 7-DoF arms (Panda, KUKA iiwa).

The Panda is our shipped copy when ``touchloc.meshes`` has it; until then a copy of
pybullet_data's Panda with its finger joints fixed (7 DoF), written to a temp folder.
"""

from __future__ import annotations

import re
from pathlib import Path

import pybullet_data
import pytest

from touchloc.envs.arm import Arm
from touchloc.envs.sim import Simulator

DATA = Path(pybullet_data.getDataPath())
KUKA = DATA / "kuka_iiwa" / "model.urdf"


def shipped_panda() -> Path | None:
    from touchloc import meshes

    try:
        return meshes.urdf_path("panda")
    except (FileNotFoundError, ValueError):
        return None


def seven_dof_panda(folder: Path) -> Path:
    """pybullet_data's Panda with prismatic finger joints made fixed, mesh paths absolute."""
    src = DATA / "franka_panda" / "panda.urdf"
    text = src.read_text()
    text = re.sub(r'type="prismatic"', 'type="fixed"', text)
    text = text.replace("package://meshes/", f"{src.parent}/meshes/")
    out = folder / "panda7.urdf"
    out.write_text(text)
    return out


@pytest.fixture(scope="session")
def arm_urdfs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    panda = shipped_panda() or seven_dof_panda(tmp_path_factory.mktemp("panda"))
    return {"panda": panda, "kuka": KUKA}


def test_both_arms_have_seven_joints(arm_urdfs: dict[str, Path]) -> None:
    for urdf in arm_urdfs.values():
        with Simulator() as sim:
            assert Arm(sim, urdf).dof == 7


def contact_scenario(arm: Arm, link: int):
    """``(q_start, q_press, obstacle)`` pressing ``link`` (PyBullet index) into a sphere."""
    from touchloc.envs.scenarios import press_scenario

    return press_scenario(arm, link)
