"""The robot's model error: what the simulated arm has that the robot's nominal model lacks.

The simulated arm is the physical truth: the shipped URDF, plus joint friction (an explicit
torque ``−τ_f(q̇)`` added to every command, in the simulation only) and an optional unknown
payload on the last moving link. What the robot knows is a :class:`NominalModel`: the same
URDF's kinematics and inertials in a second, meshless PyBullet client, with every link's
mass, centre of mass and inertia perturbed per episode, and (if the preset says so) its own
estimate of the friction. The computed-torque controller and the momentum observer use the
nominal M and h; contacts and Jacobians (the ground truth) stay the simulated arm's.

:class:`ModelErrorSpec` holds a preset's sizes (``sensors.yaml``'s ``model:``),
:func:`draw_model_error` one episode's draw, :func:`model_error_rms` the RMS torque error
(per joint) the observer sees in the task's motions: the detector's noise model adds it
(DESIGN §4.7).
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p

from touchloc.envs.dynamics import RigidBodyModel
from touchloc.envs.sim import Client
from touchloc.meshes import FrictionSpec, RobotSpec


@dataclass(frozen=True)
class ModelErrorSpec:
    """Sizes of the model error (see ``sensors.yaml``): ``mass``, ``inertia`` relative stds per
    link; ``com`` std (m) per coordinate; ``friction`` the scale of the robot's friction in the
    simulated joints; ``friction_compensated`` whether the nominal model adds a friction
    estimate, off by a relative ``friction_error`` (std, per joint and episode); ``payload``
    ``(lo, hi)`` kg on the last moving link, uniform."""

    mass: float = 0.0
    com: float = 0.0
    inertia: float = 0.0
    friction: float = 0.0
    friction_compensated: bool = False
    friction_error: float = 0.0
    payload: tuple[float, float] = (0.0, 0.0)

    @property
    def active(self) -> bool:
        """Whether the nominal model differs from the simulated arm at all."""
        return bool(self.mass or self.com or self.inertia or self.friction or self.payload[1])


class Friction:
    """Joint friction ``τ_f(q̇)`` (n,) N·m of a :class:`~touchloc.meshes.FrictionSpec`:
    ``a/(1+e^(−s(q̇+o))) − a/(1+e^(−s o)) + v q̇`` (Gaz et al. 2019's sigmoid, zero at rest,
    plus a viscous term), times ``scale``; the torque a joint loses to it is ``τ_f(q̇)``."""

    def __init__(self, spec: FrictionSpec, dof: int, scale: float = 1.0) -> None:
        def vec(x: tuple[float, ...]) -> np.ndarray:
            return np.zeros(dof) if not x else np.asarray(x, float)

        self.a = scale * vec(spec.amplitude)
        self.s = vec(spec.steepness)
        self.o = vec(spec.offset)
        self.v = scale * vec(spec.viscous)
        self._a0 = self.a / (1.0 + np.exp(-self.s * self.o))
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def any(self) -> bool:
        """Whether any joint has friction."""
        return bool(np.any(self.a) or np.any(self.v))

    def __call__(self, qd: np.ndarray) -> np.ndarray:
        # the simulated joints and the nominal model's estimate ask at the same q̇ every step
        last = self._last
        if last is not None and np.array_equal(last[0], qd):
            return last[1].copy()
        tau = self.a / (1.0 + np.exp(-self.s * (qd + self.o))) - self._a0 + self.v * qd
        self._last = (np.array(qd, float), tau.copy())
        return tau


@dataclass
class ModelError:
    """One episode's draw, per PyBullet link index of the arm (non-base links):
    ``mass_factor`` (n_links,), ``com_shift`` (n_links, 3) m in the link frame,
    ``inertia_factor`` (n_links,); ``friction_factor`` (n,) the nominal friction estimate
    relative to the true one (0: not compensated); ``payload`` kg."""

    mass_factor: np.ndarray
    com_shift: np.ndarray
    inertia_factor: np.ndarray
    friction_factor: np.ndarray
    payload: float = 0.0


def draw_model_error(spec: ModelErrorSpec, n_links: int, dof: int,
                     rng: np.random.Generator) -> ModelError:
    """One episode's :class:`ModelError` from ``rng`` (always the same draws in the same order,
    so a seed gives one episode). Factors are kept above 0.2 (a link never loses most of its
    mass or inertia)."""
    fm = np.maximum(0.2, 1.0 + spec.mass * rng.standard_normal(n_links))
    dc = spec.com * rng.standard_normal((n_links, 3))
    fi = np.maximum(0.2, 1.0 + spec.inertia * rng.standard_normal(n_links))
    eps = spec.friction_error * rng.standard_normal(dof)
    ff = np.maximum(0.0, 1.0 + eps) if spec.friction_compensated else np.zeros(dof)
    lo, hi = spec.payload
    payload = float(rng.uniform(lo, hi)) if hi > 0 else 0.0
    return ModelError(fm, dc, fi, ff, payload)


def exact_model_error(n_links: int, dof: int, compensated: bool) -> ModelError:
    """No rigid-body error; the friction estimate exact if ``compensated``, else absent."""
    return ModelError(np.ones(n_links), np.zeros((n_links, 3)), np.ones(n_links),
                      np.ones(dof) if compensated else np.zeros(dof))


_INERTIA = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


@dataclass
class _Inertial:
    mass: float
    xyz: np.ndarray
    inertia: dict[str, float] = field(default_factory=dict)


class NominalModel:
    """What the robot knows of its own rigid-body dynamics: ``urdf``'s kinematics and
    inertials in a private meshless PyBullet client, perturbed by :meth:`load`.

    ``link_names`` are the arm's by PyBullet link index (the same URDF gives the same
    order); ``friction`` the robot's friction law, which the model adds times
    ``ModelError.friction_factor``; ``gravity`` (3,) m/s² the simulator's. :meth:`dynamics`
    gives ``(M, h)`` at a state: PyBullet's for the nominal body, or with ``compiled`` the
    compiled :class:`~touchloc.envs.dynamics.RigidBodyModel` of its inertials (:attr:`rigid`).
    """

    def __init__(self, urdf: Path, link_names: list[str], friction: Friction,
                 gravity: tuple[float, float, float] = (0.0, 0.0, -9.81),
                 compiled: bool = False) -> None:
        self.urdf = Path(urdf)
        self.compiled = bool(compiled)
        self.link_names = list(link_names)
        self.friction = friction
        self._root = ET.parse(self.urdf).getroot()
        for link in self._root.findall("link"):
            for tag in ("visual", "collision"):
                for el in link.findall(tag):
                    link.remove(el)
        self._inertials: dict[str, _Inertial] = {}
        for link in self._root.findall("link"):
            el = link.find("inertial")
            if el is None:
                continue
            m = el.find("mass")
            o = el.find("origin")
            i = el.find("inertia")
            xyz = np.array([float(x) for x in o.get("xyz", "0 0 0").split()]) if o is not None \
                else np.zeros(3)
            self._inertials[link.get("name")] = _Inertial(
                float(m.get("value", 0.0)) if m is not None else 0.0, xyz,
                {k: float(i.get(k, 0.0)) for k in _INERTIA} if i is not None else {})
        self._tmp = tempfile.TemporaryDirectory(prefix="touchloc-nominal-")
        self._c = Client(p.DIRECT)
        self._gravity = tuple(gravity)
        self._c.setGravity(*gravity)
        self._c.setPhysicsEngineParameter(enableFileCaching=0)
        self._loads = 0
        self.id: int | None = None
        #: the compiled model of the loaded nominal body (``compiled`` only; None before load)
        self.rigid: RigidBodyModel | None = None
        self.error: ModelError | None = None
        self._comp = np.zeros(0)

    def close(self) -> None:
        """Disconnect the private client and remove its URDF files."""
        if self._c is not None:
            self._c.disconnect()
            self._c = None
            self._tmp.cleanup()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: the client may be gone already
            pass

    def load(self, error: ModelError) -> None:
        """Rebuild the nominal body with ``error`` applied to the URDF's inertials."""
        root = ET.fromstring(ET.tostring(self._root))
        index = {name: i for i, name in enumerate(self.link_names)}
        for link in root.findall("link"):
            name = link.get("name")
            base = self._inertials.get(name)
            if name not in index or base is None:
                continue
            i = index[name]
            el = link.find("inertial")
            m = el.find("mass")
            if m is None:
                m = ET.SubElement(el, "mass")
            m.set("value", repr(base.mass * float(error.mass_factor[i])))
            o = el.find("origin")
            if o is None:
                o = ET.SubElement(el, "origin")
            o.set("xyz", " ".join(repr(float(x)) for x in base.xyz + error.com_shift[i]))
            if base.inertia:
                it = el.find("inertia")
                for k in _INERTIA:
                    it.set(k, repr(base.inertia[k] * float(error.inertia_factor[i])))
        self._loads += 1
        path = Path(self._tmp.name) / f"nominal{self._loads}.urdf"
        path.write_bytes(ET.tostring(root))
        if self.id is not None:
            # not removeBody: PyBullet keeps its inverse-dynamics tree per body id, and a new
            # body with a reused id would get the old body's masses
            self._c.resetSimulation()
            self._c.setGravity(*self._gravity)
            (path.parent / f"nominal{self._loads - 1}.urdf").unlink(missing_ok=True)
        self.id = self._c.loadURDF(str(path), useFixedBase=True,
                                   flags=p.URDF_USE_INERTIA_FROM_FILE)
        if self.compiled:  # the nominal body's inertials, as PyBullet read them
            self.rigid = (RigidBodyModel.from_body(self._c, self.id, self.urdf, self._gravity)
                          if self.rigid is None else self.rigid.with_inertials(self._c, self.id))
        self.error = error
        self._comp = error.friction_factor if self.friction.any else np.zeros(0)
        self._zeros: list[float] | None = None

    def dynamics(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nominal ``M(q)`` (n, n) kg·m² and ``h(q, q̇) = C q̇ + g + τ̂_f(q̇)`` (n,) N·m."""
        if self.rigid is not None:
            M, h = self.rigid.dynamics(q, qd)
            if self._comp.size and self._comp.any():
                h += self._comp * self.friction(qd)
            return M, h
        ql = q.tolist()
        if self._zeros is None:
            self._zeros = [0.0] * len(ql)
        M = np.array(self._c.calculateMassMatrix(self.id, ql), float)
        h = np.array(self._c.calculateInverseDynamics(self.id, ql, qd.tolist(), self._zeros),
                     float)
        if self._comp.size and self._comp.any():
            h += self._comp * self.friction(qd)
        return M, h

    def pybullet_dynamics(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rigid-body part of :meth:`dynamics` (no friction) by PyBullet's
        ``calculateMassMatrix`` and ``calculateInverseDynamics`` of the nominal body."""
        ql = [float(x) for x in q]
        M = np.array(self._c.calculateMassMatrix(self.id, ql), float)
        h = np.array(self._c.calculateInverseDynamics(
            self.id, ql, [float(x) for x in qd], [0.0] * len(ql)), float)
        return M, h

    def link_inertials(self) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """Per link index: (mass kg, local inertia diagonal (3,) kg·m², COM (3,) m in the
        link frame), as the nominal body holds them."""
        return [link_inertial(self._c, self.id, i) for i in range(len(self.link_names))]


def link_inertial(client, body: int, link: int) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass kg, local inertia diagonal (3,) kg·m², COM position (3,) m in the URDF link frame)
    of PyBullet ``link`` of ``body``."""
    info = client.getDynamicsInfo(body, link)
    # the inertial frame's position in the link (joint) frame: PyBullet's getLinkState
    # convention, whose localInertialFramePosition is that offset
    state = client.getLinkState(body, link)
    return float(info[0]), np.array(info[2], float), np.array(state[2], float)


def task_moves(spec: RobotSpec | None, lower: np.ndarray, upper: np.ndarray,
               has_limits: np.ndarray, n: int, rng: np.random.Generator,
               speed: float | np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` moves the robot makes, ``(q0 (n, dof), d (n, dof), T (n, 1))``: start ``q0``
    uniform in the task's ``q_center ± q_spread`` (inside the joint limits), displacement
    ``d`` of the task's length over its ``move_joints`` in a random direction, duration ``T``
    s of the nominal smoothstep with peak joint speed ``speed`` rad/s (a scalar or one per
    move, (n, 1); default the task's ``nominal_speed``). Without a task spec: the middle half
    of the joint ranges, every joint, 1 rad moves at 0.6 rad/s."""
    dof = lower.shape[0]
    if spec is not None:
        t = spec.task
        center, spread = np.asarray(t.q_center), np.asarray(t.q_spread)
        joints, (m_lo, m_hi), v = list(t.move_joints), t.move, t.nominal_speed
    else:
        center = np.where(has_limits, 0.5 * (lower + upper), 0.0)
        spread = np.where(has_limits, 0.25 * (upper - lower), 1.0)
        joints, (m_lo, m_hi), v = list(range(dof)), (1.0, 1.0), 0.6
    v = v if speed is None else speed
    lo = np.where(has_limits, lower + 0.05, -np.inf)
    hi = np.where(has_limits, upper - 0.05, np.inf)
    q0 = np.clip(center + spread * rng.uniform(-1.0, 1.0, (n, dof)), lo, hi)
    u = rng.standard_normal((n, len(joints)))
    d = np.zeros((n, dof))
    d[:, joints] = u / np.linalg.norm(u, axis=1, keepdims=True) * rng.uniform(m_lo, m_hi,
                                                                             (n, 1))
    d = np.clip(q0 + d, lo, hi) - q0
    T = 1.5 * np.maximum(np.abs(d).max(axis=1, keepdims=True), 1e-6) / v
    return q0, d, T


def task_motions(spec: RobotSpec | None, lower: np.ndarray, upper: np.ndarray,
                 has_limits: np.ndarray, n: int, rng: np.random.Generator,
                 speed: float | np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """``n`` states ``(q0, q, q̇, q̈)`` (each (n, dof)) along :func:`task_moves`' moves at a
    uniform phase of the smoothstep (rad, rad/s, rad/s²); ``q0`` is the move's start."""
    q0, d, T = task_moves(spec, lower, upper, has_limits, n, rng, speed)
    s = rng.uniform(0.0, 1.0, (n, 1))
    q = q0 + (3 * s**2 - 2 * s**3) * d
    qd = 6 * s * (1 - s) / T * d
    qdd = 6 * (1 - 2 * s) / T**2 * d
    return q0, q, qd, qdd


def policy_motions(spec: RobotSpec | None, lower: np.ndarray, upper: np.ndarray,
                   has_limits: np.ndarray, n: int, rng: np.random.Generator,
                   max_speed: float, omega: float) -> tuple[np.ndarray, ...]:
    """``n`` states ``(q0, q, q̇, q̈)`` of the motions a controller commands after a contact:
    ``q0`` and ``q`` two of :func:`task_moves`' starts, every joint's speed uniform in
    ``±max_speed`` and acceleration in ``±omega · max_speed`` (the tracking controller's
    response to a velocity step of ``max_speed``)."""
    dof = lower.shape[0]
    q0 = task_moves(spec, lower, upper, has_limits, n, rng)[0]
    q = task_moves(spec, lower, upper, has_limits, n, rng)[0]
    qd = max_speed * rng.uniform(-1.0, 1.0, (n, dof))
    qdd = omega * max_speed * rng.uniform(-1.0, 1.0, (n, dof))
    return q0, q, qd, qdd


def residual_torques(truth: NominalModel, nominal: NominalModel, sim_friction: Friction,
                     samples: tuple[np.ndarray, ...]) -> np.ndarray:
    """What the tared observer reads in free motion from model error alone, (n_samples, dof)
    N·m: ``(M − M̂) q̈ + (h − ĥ) + τ_f`` at each sample (``truth`` the simulated arm's rigid
    bodies, ``sim_friction`` its joints' ``τ_f``), minus the same at rest at the sample's
    start ``q0`` (the tare)."""
    q0s, qs, qds, qdds = samples
    out = np.empty_like(qs)
    zero = np.zeros(qs.shape[1])

    def err(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        M, h = truth.dynamics(q, qd)
        Mn, hn = nominal.dynamics(q, qd)
        return (M - Mn) @ qdd + h - hn + sim_friction(qd)

    for k in range(qs.shape[0]):
        out[k] = err(qs[k], qds[k], qdds[k]) - err(q0s[k], zero, zero)
    return out


def with_payload(error: ModelError, link: int, link_mass: float, kg: float) -> ModelError:
    """The exact rigid bodies plus ``kg`` at the centre of mass of PyBullet ``link`` (whose
    URDF mass is ``link_mass``): what the simulated arm is under that payload."""
    fm = np.ones_like(error.mass_factor)
    if kg and link_mass > 0:
        fm[link] = (link_mass + kg) / link_mass
    return ModelError(fm, np.zeros_like(error.com_shift), np.ones_like(error.inertia_factor),
                      np.zeros_like(error.friction_factor))


def model_error_rms(spec: ModelErrorSpec, urdf: Path, link_names: list[str],
                    payload_link: int, friction: FrictionSpec, robot: RobotSpec | None,
                    lower: np.ndarray, upper: np.ndarray, has_limits: np.ndarray,
                    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81),
                    speed_scale: tuple[float, float] = (1.0, 1.0),
                    draws: int = 8, samples: int = 40, seed: int = 0) -> np.ndarray:
    """RMS (n,) N·m per joint of :func:`residual_torques` over ``draws`` model errors of
    ``spec`` × ``samples`` task motions each (:func:`task_motions`, at the task's nominal speed
    times a factor uniform in ``speed_scale``) and as many :func:`policy_motions` (the
    robot.yaml's controller ``max_speed`` and ``omega``; 0.8 rad/s and 30 rad/s without one),
    from a fixed ``seed``: the torque the tared observer reads in free motion from model error
    alone. Zero for an inactive spec."""
    dof = lower.shape[0]
    if not spec.active:
        return np.zeros(dof)
    rng = np.random.default_rng(seed)
    fr = Friction(friction, dof, spec.friction)
    nominal = NominalModel(urdf, link_names, fr, gravity)
    truth = NominalModel(urdf, link_names, fr, gravity)
    base = truth._inertials
    link_mass = base[link_names[payload_link]].mass if link_names[payload_link] in base else 0.0
    try:
        res = []
        for _ in range(draws):
            err = draw_model_error(spec, len(link_names), dof, rng)
            nominal.load(err)
            truth.load(with_payload(err, payload_link, link_mass, err.payload))
            v = None
            if tuple(speed_scale) != (1.0, 1.0):
                v0 = robot.task.nominal_speed if robot is not None else 0.6
                v = v0 * rng.uniform(*speed_scale, (samples, 1))
            motions = task_motions(robot, lower, upper, has_limits, samples, rng, v)
            res.append(residual_torques(truth, nominal, fr, motions))
            vmax, omega = ((robot.controller.max_speed, robot.controller.omega)
                           if robot is not None else (0.8, 30.0))
            motions = policy_motions(robot, lower, upper, has_limits, samples, rng, vmax, omega)
            res.append(residual_torques(truth, nominal, fr, motions))
    finally:
        nominal.close()
        truth.close()
    r = np.concatenate(res)
    return np.sqrt(np.mean(r**2, axis=0))
