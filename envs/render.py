"""Rendering for the recovery envs: a fixed camera, and markers for the contact points.

``rgb_array`` uses PyBullet's TinyRenderer through ``getCameraImage`` (headless, works on a
``DIRECT`` client); ``human`` is the GUI client itself. Debug lines are not drawn by
TinyRenderer, so the markers are visual-only bodies (no collision shape, so they never touch
anything): blue for the estimated contact point, green for the true one. A marker is hidden
by moving it far below the scene.
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from touchloc.envs.sim import Simulator

_HIDDEN = (0.0, 0.0, -100.0)
EST_RGBA = (0.1, 0.3, 1.0, 1.0)
TRUE_RGBA = (0.1, 0.9, 0.2, 1.0)


class Renderer:
    """Camera ``camera`` = dict(target (3,) m, distance m, yaw deg, pitch deg) on ``sim``."""

    def __init__(self, sim: Simulator, camera: dict, width: int = 480, height: int = 360) -> None:
        if width <= 0 or height <= 0:
            raise ValueError(f"image size must be positive, got {width}x{height}")
        self.sim = sim
        self.width, self.height = int(width), int(height)
        c = sim.client
        self.view = c.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=list(camera.get("target", (0.0, 0.0, 0.5))),
            distance=float(camera.get("distance", 2.0)),
            yaw=float(camera.get("yaw", 45.0)),
            pitch=float(camera.get("pitch", -30.0)),
            roll=0.0,
            upAxisIndex=2,
        )
        self.proj = c.computeProjectionMatrixFOV(
            fov=50.0, aspect=self.width / self.height, nearVal=0.05, farVal=20.0
        )
        self.markers = [self._marker(EST_RGBA, 0.018), self._marker(TRUE_RGBA, 0.012)]

    def _marker(self, rgba: tuple[float, ...], radius: float) -> int:
        c = self.sim.client
        vis = c.createVisualShape(p.GEOM_SPHERE, radius=radius, rgbaColor=list(rgba))
        return c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=-1,
                                 baseVisualShapeIndex=vis, basePosition=list(_HIDDEN))

    def mark(self, p_est: np.ndarray | None, p_true: np.ndarray | None) -> None:
        """Place the estimated and true contact markers ((3,) m each; None hides one)."""
        c = self.sim.client
        for body, pos in zip(self.markers, (p_est, p_true), strict=True):
            where = _HIDDEN if pos is None else [float(x) for x in pos]
            c.resetBasePositionAndOrientation(body, where, (0.0, 0.0, 0.0, 1.0))

    def rgb(self) -> np.ndarray:
        """(height, width, 3) uint8 image."""
        _, _, px, _, _ = self.sim.client.getCameraImage(
            self.width, self.height, self.view, self.proj, renderer=p.ER_TINY_RENDERER
        )
        return np.asarray(px, dtype=np.uint8).reshape(self.height, self.width, 4)[..., :3].copy()
