"""PyBullet facade: one physics client per instance, bodies by name, 1 kHz stepping.

Every PyBullet call goes through ``self.client`` (a :class:`Client`), which passes this
instance's client id, so two ``Simulator`` objects in one process never share state.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pybullet as p

TIMESTEP = 1e-3  # s; every estimator and the ground truth assume one fixed step


class ContactPoint(NamedTuple):
    """One contact point of the last physics step, as PyBullet reports it (body ids, link
    indices with -1 for a base). Positions m in world W; ``normal_BA`` (3,) unit points from B
    towards A; Bullet applies ``normal_force · normal_BA + friction1 · dir1 + friction2 · dir2``
    (N) to A and the opposite to B."""

    flag: int
    body_a: int
    body_b: int
    link_a: int
    link_b: int
    p_WA: tuple[float, float, float]
    p_WB: tuple[float, float, float]
    normal_BA: tuple[float, float, float]
    distance: float  # m, negative when penetrating
    normal_force: float
    friction1: float
    dir1: tuple[float, float, float]
    friction2: float
    dir2: tuple[float, float, float]


class JointInfo(NamedTuple):
    """One joint of a body (PyBullet's joint index = its child link's index)."""

    index: int
    name: str
    type: int  # pybullet.JOINT_REVOLUTE, JOINT_PRISMATIC, JOINT_FIXED, ...
    lower: float  # position limit; lower > upper means none
    upper: float
    max_force: float  # effort limit (N·m or N; 0: none given)
    max_velocity: float  # rad/s or m/s (0: none given)
    link_name: str  # its child link
    axis_I: tuple[float, float, float]  # in the child link's inertial frame
    parent: int  # parent link index (-1: the base)


def display_available() -> bool:
    """Whether a GUI window can open: on Linux a ``DISPLAY`` or ``WAYLAND_DISPLAY`` is set."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class Simulator:
    """One PyBullet world. ``DIRECT`` (headless) unless ``gui=True``.

    Hooks registered with ``add_pre_step`` / ``add_post_step`` run around every physics
    substep, which is how the arm re-sends its torque command each step (PyBullet forgets
    a ``TORQUE_CONTROL`` command after one ``stepSimulation``).

    ``physics_time``: wall seconds spent inside ``stepSimulation`` while ``time_physics`` is
    True (off by default: two clock reads per step), the floor of any step's cost.
    """

    def __init__(
        self,
        gui: bool = False,
        timestep: float = TIMESTEP,
        gravity: tuple[float, float, float] = (0.0, 0.0, -9.81),
    ) -> None:
        if not timestep > 0.0:
            raise ValueError(f"timestep must be positive, got {timestep}")
        if gui and not display_available():
            # PyBullet's GUI connect without a display exits the whole process (or hangs)
            raise RuntimeError(
                "a PyBullet GUI needs a display, and neither DISPLAY nor WAYLAND_DISPLAY is "
                "set: use render_mode='rgb_array' (or None) on a headless machine"
            )
        self.client = Client(p.GUI if gui else p.DIRECT)
        self.timestep = float(timestep)
        self.gravity = tuple(float(g) for g in gravity)
        self.client.setTimeStep(self.timestep)
        self.client.setGravity(*self.gravity)
        self.bodies: dict[str, int] = {}
        self.time = 0.0  # s of simulated time since construction
        self.n_steps = 0
        self._pre: list[Callable[[], None]] = []
        self._post: list[Callable[[], None]] = []
        self._closed = False
        self.time_physics = False
        self.physics_time = 0.0

    # -- bodies -----------------------------------------------------------------------------
    def add_body(self, name: str, body_id: int) -> int:
        """Register ``body_id`` under ``name`` (unique); returns the id."""
        if name in self.bodies:
            raise ValueError(f"a body named {name!r} already exists")
        self.bodies[name] = int(body_id)
        return int(body_id)

    def body(self, name: str) -> int:
        """PyBullet id of the body called ``name``."""
        try:
            return self.bodies[name]
        except KeyError:
            raise KeyError(f"no body named {name!r}; bodies are {sorted(self.bodies)}") from None

    def body_name(self, body_id: int) -> str:
        """Name under which ``body_id`` was registered (or ``body<id>`` if unnamed)."""
        for name, i in self.bodies.items():
            if i == body_id:
                return name
        return f"body{body_id}"

    def remove_body(self, name: str) -> None:
        """Delete the body ``name`` from the world."""
        self.client.removeBody(self.bodies.pop(name))

    def set_compliance(self, body_id: int, stiffness: float, damping: float) -> None:
        """Compliant contact on ``body_id``'s base: a spring ``stiffness`` N/m and dashpot
        ``damping`` N·s/m along the normal instead of PyBullet's rigid contact."""
        self.client.changeDynamics(body_id, -1, contactStiffness=float(stiffness),
                                   contactDamping=float(damping))

    def ignore_collisions(self, body_a: int, link_a: int, body_b: int, link_b: int) -> None:
        """Never collide link ``link_a`` of ``body_a`` with ``link_b`` of ``body_b``
        (-1: the base)."""
        self.client.setCollisionFilterPair(body_a, body_b, link_a, link_b, 0)

    def add_floor(self, z: float, name: str = "floor") -> int:
        """A static plane at height ``z`` m (normal +z); returns its id."""
        c = self.client
        col = c.createCollisionShape(p.GEOM_PLANE)
        # a plane has no visual of its own in PyBullet (it warns): a thin slab shows it
        vis = c.createVisualShape(p.GEOM_BOX, halfExtents=[2.0, 2.0, 1e-3],
                                  visualFramePosition=[0.0, 0.0, -1e-3],
                                  rgbaColor=[0.85, 0.85, 0.8, 1.0])
        body = c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=col,
                                 baseVisualShapeIndex=vis, basePosition=[0.0, 0.0, float(z)])
        return self.add_body(name, body)

    def contact_points(self, body_id: int) -> list[ContactPoint]:
        """Every contact point of the last physics step that involves ``body_id`` (as A or as
        B: PyBullet lists a pair once, in either order)."""
        cps = self.client.getContactPoints(bodyA=body_id)
        return [ContactPoint._make(cp) for cp in cps] if cps else []

    # -- reading bodies ---------------------------------------------------------------------
    def base_link_name(self, body_id: int) -> str:
        """Name of the base link of ``body_id``."""
        return self.client.getBodyInfo(body_id)[0].decode()

    def joint_infos(self, body_id: int) -> list[JointInfo]:
        """Every joint of ``body_id``, by index."""
        out = []
        for j in range(self.client.getNumJoints(body_id)):
            i = self.client.getJointInfo(body_id, j)
            out.append(JointInfo(index=i[0], name=i[1].decode(), type=i[2], lower=i[8],
                                 upper=i[9], max_force=i[10], max_velocity=i[11],
                                 link_name=i[12].decode(), axis_I=i[13], parent=i[16]))
        return out

    def inertial_frame(self, body_id: int, link: int) -> tuple[tuple, tuple]:
        """Pose (position (3,) m, quaternion xyzw) of ``link``'s inertial frame in its URDF
        link frame (-1: the base)."""
        dyn = self.client.getDynamicsInfo(body_id, link)
        return dyn[3], dyn[4]

    def rotation(self, quaternion) -> np.ndarray:
        """(3, 3) rotation matrix of an xyzw ``quaternion``."""
        return np.array(self.client.getMatrixFromQuaternion(quaternion), float).reshape(3, 3)

    def joint_states(self, body_id: int, joints: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (len(joints),) of ``joints`` of ``body_id``."""
        states = self.client.getJointStates(body_id, joints)
        return (np.array([s[0] for s in states], float),
                np.array([s[1] for s in states], float))

    def link_frames(self, body_id: int, links: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """URDF link frames of ``links`` of ``body_id``: ``p_WL`` (k, 3) m, ``R_WL``
        (k, 3, 3)."""
        states = self.client.getLinkStates(body_id, links, computeForwardKinematics=True)
        p_WL = np.array([s[4] for s in states], float)
        R_WL = np.array([self.client.getMatrixFromQuaternion(s[5]) for s in states], float)
        return p_WL, R_WL.reshape(len(links), 3, 3)

    def base_frame(self, body_id: int) -> tuple[np.ndarray, np.ndarray]:
        """URDF base-link frame of ``body_id``: ``p_WB`` (3,) m, ``R_WB`` (3, 3)."""
        c = self.client
        pos, orn = c.getBasePositionAndOrientation(body_id)
        # PyBullet reports the base's inertial frame; undo its offset
        inv_pos, inv_orn = c.invertTransform(*self.inertial_frame(body_id, -1))
        pos, orn = c.multiplyTransforms(pos, orn, inv_pos, inv_orn)
        return np.array(pos), np.array(c.getMatrixFromQuaternion(orn)).reshape(3, 3)

    # -- stepping ---------------------------------------------------------------------------
    def add_pre_step(self, fn: Callable[[], None]) -> None:
        """Run ``fn()`` before every physics substep."""
        self._pre.append(fn)

    def add_post_step(self, fn: Callable[[], None]) -> None:
        """Run ``fn()`` after every physics substep."""
        self._post.append(fn)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps of ``timestep`` seconds each."""
        if self._closed:
            raise RuntimeError("simulator is closed")
        step = self.client.stepSimulation
        for _ in range(int(n)):
            for fn in self._pre:
                fn()
            if self.time_physics:
                t0 = time.perf_counter()
                step()
                self.physics_time += time.perf_counter() - t0
            else:
                step()
            self.time += self.timestep
            self.n_steps += 1
            for fn in self._post:
                fn()

    # -- lifetime ---------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Disconnect; safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        try:
            self.client.disconnect()
        except p.error:
            pass  # already disconnected (e.g. GUI window closed by the user)
        self.bodies.clear()
        self._pre.clear()
        self._post.clear()

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        # the Client disconnects in its own __del__; just mark ourselves closed.
        self._closed = True


class Client:
    """One PyBullet connection: ``client.f(...)`` calls ``pybullet.f(..., physicsClientId=id)``.

    Like pybullet_utils' BulletClient, but it connects without an ``options`` string (which
    makes PyBullet print ``argv[0]=`` on every connect) and binds each function once instead
    of on every attribute access, which matters in a 1 kHz loop.
    """

    def __init__(self, mode: int) -> None:
        self._pid = os.getpid()
        self._id = p.connect(mode)
        if self._id < 0:
            raise RuntimeError("could not connect to PyBullet")

    @property
    def id(self) -> int:
        return self._id

    def __getattr__(self, name: str):
        attr = getattr(p, name)
        if callable(attr) and name != "disconnect":
            attr = functools.partial(attr, physicsClientId=self._id)
            self.__dict__[name] = attr  # later lookups skip __getattr__
        return attr

    def disconnect(self) -> None:
        if self._id >= 0:
            cid, self._id = self._id, -1
            p.disconnect(physicsClientId=cid)

    def __getstate__(self):
        raise TypeError("a PyBullet connection cannot be pickled")

    def __del__(self) -> None:
        if getattr(self, "_id", -1) >= 0 and self._pid == os.getpid():
            try:
                self.disconnect()
            except p.error:
                pass
