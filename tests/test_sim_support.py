"""Robots for the simulation tests: the two 7-DoF arms (Panda, KUKA iiwa).

The Panda is our shipped copy when ``touchloc.meshes`` has it; until then a copy of
pybullet_data's Panda with its finger joints fixed (7 DoF), written to a temp folder.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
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
    """Start/end configurations sweeping ``link`` (PyBullet index) into a sphere placed on
    its path; returns ``(q_start, q_end, obstacle)``."""
    from touchloc.envs.scenarios import obstacle_on_path

    for bend in (0.5, -0.5):
        q0 = arm.home.copy()
        q0[1] += bend
        q0[3] += 0.8
        q0 = np.clip(q0, arm.lower + 0.2, arm.upper - 0.2)  # keep joint-limit forces out
        for yaw in (0.8, -0.8):
            q1 = q0.copy()
            q1[0] += yaw
            for at in (0.7, 0.5, 0.85):
                try:
                    obstacle = obstacle_on_path(arm, link, q0, q1, radius=0.02, at=at)
                except ValueError:
                    continue
                # Press just past the first touch: a steady force, no torque saturation.
                return q0, q0 + (at + 0.03) * (q1 - q0), obstacle
    raise AssertionError(f"could not place an obstacle on link {link}'s path")
