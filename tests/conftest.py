"""Shared fixtures: robot models are loaded once per session (meshes take a second or two)."""

from __future__ import annotations

import pytest

from touchloc.localize import RobotModel
from touchloc.meshes import urdf_path


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "slow: costs tens of seconds (its docstring gives the budget); deselect with "
                   "-m 'not slow' for a quick run")


@pytest.fixture(scope="session")
def panda_visual() -> RobotModel:
    return RobotModel.from_urdf(urdf_path("panda"), surface="visual")


@pytest.fixture(scope="session")
def planar_model() -> RobotModel:
    return RobotModel.from_urdf(urdf_path("planar"))
