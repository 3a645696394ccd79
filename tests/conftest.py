"""Shared fixtures: robot models are loaded once per session (meshes take a second or two)."""

from __future__ import annotations

import pytest

from touchloc.localize import RobotModel
from touchloc.meshes import urdf_path


@pytest.fixture(scope="session")
def panda_visual() -> RobotModel:
    return RobotModel.from_urdf(urdf_path("panda"), surface="visual")


@pytest.fixture(scope="session")
def planar_model() -> RobotModel:
    return RobotModel.from_urdf(urdf_path("planar"))
