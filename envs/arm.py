"""A fixed-base arm under torque control, with a computed-torque tracking controller.

Joint vectors (``q``, ``qd``, torques) run over the URDF's *movable* joints in PyBullet's
joint order, because ``calculateJacobian``/``calculateMassMatrix``/``calculateInverseDynamics``
want every movable DoF (9 on pybullet_data's Panda with its fingers, 7 on our shipped copy).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p
from numba import njit

from touchloc.envs.dynamics import RigidBodyModel
from touchloc.envs.sim import Simulator

_DEFAULT_OMEGA = 30.0  # rad/s, closed-loop bandwidth of the tracking controller
_DEFAULT_ZETA = 1.0
_LIMIT_MARGIN = 0.02  # rad (or m) kept between a tracking target and a joint's position limit
# Integral action, only under a nominal model (DESIGN §4.7): k_i = ω³/4 keeps
# s³ + 2ζω s² + ω² s + k_i stable (k_i < 2ζω³) with a slow pole near −ω/4, and its
# acceleration is capped at that of a _I_CAP rad position error so contacts cannot wind it up.
_I_FACTOR = 0.25
_I_CAP = 0.1
_I_SATURATED = 0.95  # of the effort limit: the integral holds while any torque is above it


def resolve_urdf(robot: str | Path) -> Path:
    """Path of a URDF given a shipped robot name ('planar', 'curved', 'panda') or a path."""
    from touchloc import meshes

    if isinstance(robot, str) and robot in meshes.ROBOTS:
        return meshes.load_robot(robot).urdf
    path = Path(robot).expanduser()
    if not path.is_file():
        raise FileNotFoundError(
            f"URDF not found: {str(robot)!r} is neither a file nor a shipped robot "
            f"({sorted(meshes.ROBOTS)})"
        )
    return path.resolve()


@njit(cache=True)
def _alpha_range(c0, c1, lo, hi):
    """Interval of α in [0, 1] with ``lo <= c0 + α c1 <= hi`` for every entry (may be empty)."""
    a_lo, a_hi = 0.0, 1.0
    for i in range(c0.shape[0]):
        c = c1[i]
        if c == 0.0:
            if c0[i] < lo[i] or c0[i] > hi[i]:
                return 1.0, 0.0
            continue
        x = (lo[i] - c0[i]) / c
        y = (hi[i] - c0[i]) / c
        if c < 0.0:
            x, y = y, x
        a_lo = max(a_lo, x)
        a_hi = min(a_hi, y)
    return a_lo, a_hi


@njit(cache=True)
def _tracking_torque(q, qd, q_d, qd_d, qdd_d, M, h, kp, kd, emax, vmax, dt):
    """Computed torque ``M (q̈_d + α a_pd) + h`` with the largest α ∈ [0, 1] that keeps every
    torque within ``emax`` and every next-step velocity within ``vmax`` (see control_torque)."""
    a_pd = kp * (q_d - q) + kd * (qd_d - qd)
    tau0 = M @ qdd_d + h
    m = M @ a_pd
    a_lo, a_hi = _alpha_range(tau0, m, -emax, emax)
    v_lo, v_hi = _alpha_range(qd + dt * qdd_d, dt * a_pd, -vmax, vmax)
    lo, hi = max(a_lo, v_lo), min(a_hi, v_hi)
    alpha = hi if lo <= hi else (a_hi if a_lo <= a_hi else 0.0)
    return np.minimum(np.maximum(tau0 + alpha * m, -emax), emax)


@njit(cache=True)
def _command_torque(q, qd, q_t, qd_d, qdd_d, ramp, q_lo, q_hi, integral, int_e, ki, cap, M, h,
                    kp, kd, emax, vmax, dt, integrate, lim):
    """``τ``: :func:`_tracking_torque` of the reference ``q_d`` (with ``ramp`` >= 0,
    ``q_t + ramp · q̇_d`` clipped to [q_lo, q_hi]; else ``q_t``) and the reference acceleration
    plus, with ``integral``, the capped ``k_i ∫e``. With ``integrate``, and every torque below
    ``_I_SATURATED`` of its limit, ``int_e`` += dt (q_d − q) in place, clipped to ±lim."""
    n = q.shape[0]
    q_d = np.empty(n)
    qdd = np.empty(n)
    for i in range(n):
        x = q_t[i]
        if ramp >= 0.0:
            x = min(max(q_t[i] + ramp * qd_d[i], q_lo[i]), q_hi[i])
        q_d[i] = x
        a = qdd_d[i]
        if integral:
            a = a + min(max(ki * int_e[i], -cap), cap)
        qdd[i] = a
    tau = _tracking_torque(q, qd, q_d, qd_d, qdd, M, h, kp, kd, emax, vmax, dt)
    if integrate:
        # conditional integration: while a torque saturates (a heavy arm accelerating, a
        # push) the error is the limit's, and integrating it winds up into a fling
        for i in range(n):
            if not abs(tau[i]) < _I_SATURATED * emax[i]:
                return tau
        for i in range(n):
            int_e[i] = min(max(int_e[i] + dt * (q_d[i] - q[i]), -lim), lim)
    return tau


def check_command(x: object, n: int, what: str) -> np.ndarray:
    """``x`` as a finite float array of shape (n,); ``ValueError`` naming the problem."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what} must be numeric: {e}") from e
    if a.ndim != 1 or a.shape[0] != n:
        raise ValueError(f"{what} must have shape ({n},) (one per movable joint), got {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        raise ValueError(f"{what} has non-finite entries (NaN/inf) at joints {np.flatnonzero(bad)}")
    return a


@dataclass
class PreStep:
    """Arm state captured just before a physics step (what the step's contacts refer to).

    ``q``, ``qd``: (n,) rad, rad/s. ``tau_cmd``: (n,) N·m sent for that step.
    ``p_WL``: (n_links, 3) m and ``R_WL``: (n_links, 3, 3), URDF link frames L in world W,
    indexed by PyBullet link index (filled only when the arm records link frames).
    """

    q: np.ndarray
    qd: np.ndarray
    tau_cmd: np.ndarray
    p_WL: np.ndarray | None = None
    R_WL: np.ndarray | None = None
    tau_applied: np.ndarray | None = None  # N·m the joints got: tau_cmd minus their friction


class Arm:
    """A fixed-base URDF arm in a ``Simulator``, torque-controlled every substep.

    ``robot`` is a shipped robot name or a URDF path. ``expected_dof`` (optional) makes a
    URDF with a different number of movable joints a ``ValueError``. Links' linear/angular
    and joint damping are zeroed so that the rigid-body model (mass matrix, inverse dynamics)
    plus the explicit joint friction of :meth:`set_friction` is the whole physics.

    What the robot knows of itself is separate (:meth:`set_model`): without a nominal model
    the controller and :meth:`dynamics` use the simulated body's exact M and h; with one,
    theirs. ``compiled_dynamics``: the exact M and h (and a nominal model's that
    :class:`~touchloc.envs.sensing.Sensing` builds) from the compiled
    :class:`~touchloc.envs.dynamics.RigidBodyModel` instead of PyBullet's two calls (equal to
    ~1e-13, so trajectories part at rounding level; the envs keep PyBullet's, which their
    recorded rollouts hold: docs/DESIGN.md). ``mass_matrix``/``inverse_dynamics`` and friends
    are always PyBullet's for the simulated body (ground truth; PyBullet builds their tree on
    first use and does not update it on a later ``changeDynamics``, e.g. :meth:`set_payload`).
    """

    def __init__(
        self,
        sim: Simulator,
        robot: str | Path,
        name: str = "arm",
        base_position: tuple[float, float, float] = (0.0, 0.0, 0.0),
        base_orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
        expected_dof: int | None = None,
        use_inertia_from_file: bool = True,
        record_link_frames: bool = True,
        compiled_dynamics: bool = False,
    ) -> None:
        self.sim = sim
        self.urdf = resolve_urdf(robot)
        c = sim.client
        self._c = c
        flags = p.URDF_USE_INERTIA_FROM_FILE if use_inertia_from_file else 0
        try:
            self.id = c.loadURDF(
                str(self.urdf), base_position, base_orientation, useFixedBase=True, flags=flags
            )
        except p.error as e:
            raise ValueError(f"PyBullet could not load {self.urdf}: {e}") from e
        sim.add_body(name, self.id)
        self.name = name

        infos = sim.joint_infos(self.id)
        n_joints = len(infos)
        self.base_name: str = sim.base_link_name(self.id)
        self.link_names: list[str] = [info.link_name for info in infos]  # by link index
        self.joints = [info.index for info in infos if info.type != p.JOINT_FIXED]
        self.joint_names = [infos[j].name for j in self.joints]
        self.dof = len(self.joints)
        if self.dof == 0:
            sim.remove_body(name)
            raise ValueError(f"{self.urdf} has no movable joints")
        if expected_dof is not None and self.dof != expected_dof:
            sim.remove_body(name)
            raise ValueError(
                f"{self.urdf} has {self.dof} movable joints {self.joint_names}, "
                f"expected {expected_dof}"
            )
        self.lower = np.array([infos[j].lower for j in self.joints], float)
        self.upper = np.array([infos[j].upper for j in self.joints], float)
        self.has_limits = self.lower < self.upper  # PyBullet marks unlimited as lower > upper
        self.effort_limit = np.array([infos[j].max_force for j in self.joints], float)
        self.velocity_limit = np.array([infos[j].max_velocity for j in self.joints], float)

        # Joint axes in their child's URDF link frame: PyBullet reports them in the child's
        # inertial frame, rotated by the inertial orientation.
        self._axis_L = []
        for j in self.joints:
            R_LI = sim.rotation(sim.inertial_frame(self.id, j)[1])
            self._axis_L.append(R_LI @ np.array(infos[j].axis_I, float))
        self._prismatic = [infos[j].type == p.JOINT_PRISMATIC for j in self.joints]
        dof_of = {j: i for i, j in enumerate(self.joints)}
        self._chain: list[list[int]] = []  # per link: dof indices of the joints that move it
        for link in range(n_joints):
            chain, k = [], link
            while k >= 0:
                if k in dof_of:
                    chain.append(dof_of[k])
                k = infos[k].parent
            self._chain.append(sorted(chain))

        for link in range(-1, n_joints):
            c.changeDynamics(self.id, link, linearDamping=0.0, angularDamping=0.0)
        for j in range(n_joints):
            c.changeDynamics(self.id, j, jointDamping=0.0)
        # The default velocity motors would fight any torque command; switch them off once.
        c.setJointMotorControlArray(
            self.id, self.joints, p.VELOCITY_CONTROL, forces=[0.0] * self.dof
        )

        lo = np.where(self.has_limits, self.lower, -np.inf)
        hi = np.where(self.has_limits, self.upper, np.inf)
        span = np.where(self.has_limits, self.upper - self.lower, 0.0)
        self.home = np.clip(np.zeros(self.dof), lo + 0.25 * span, hi - 0.25 * span)

        self.record_link_frames = record_link_frames
        self._resets = 0
        self._base_frame: tuple[np.ndarray, np.ndarray] | None = None
        self.compiled_dynamics = bool(compiled_dynamics)
        # the simulated body's own M and h, compiled (gravity in the base frame)
        self._rigid = RigidBodyModel.from_body(
            c, self.id, self.urdf, self.base_frame()[1].T @ np.asarray(sim.gravity, float)
        ) if self.compiled_dynamics else None
        self._ramp_n0: int | None = None
        self._state_key: tuple[int, int] | None = None
        self._dyn_key: tuple[int, int, int] | None = None
        self._model = None  # the robot's nominal model (None: exact, the simulated body)
        self._model_version = 0
        self._friction = None  # the simulated joints' friction τ_f(q̇) (None: none)
        self._int_e = np.zeros(self.dof)  # ∫ (q_d − q) dt, integral action under a model
        self._payload_link = self.joints[-1]  # the last moving link carries any payload
        self._payload_base_mass = float(c.getDynamicsInfo(self.id, self._payload_link)[0])
        self.payload = 0.0
        self._zeros = [0.0] * self.dof  # zero accelerations for the bias torque
        self._emax = np.where(self.effort_limit > 0, self.effort_limit, np.inf)
        self._vmax = np.where(self.velocity_limit > 0, self.velocity_limit, np.inf)
        self._q_lo = np.where(self.has_limits, self.lower + _LIMIT_MARGIN, -np.inf)
        self._q_hi = np.where(self.has_limits, self.upper - _LIMIT_MARGIN, np.inf)
        self.set_gains(_DEFAULT_OMEGA, _DEFAULT_ZETA)
        self._tau_raw: np.ndarray | None = None
        self._target = (self.home.copy(), np.zeros(self.dof), np.zeros(self.dof))
        self.tau_cmd = np.zeros(self.dof)
        self.pre: PreStep | None = None
        sim.add_pre_step(self._pre_step)
        self.reset(self.home)

    # -- state ------------------------------------------------------------------------------
    def reset(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        """Teleport to joint positions ``q`` (n,) rad, velocities ``qd`` (n,) rad/s; hold there."""
        q = check_command(q, self.dof, "q")
        qd = np.zeros(self.dof) if qd is None else check_command(qd, self.dof, "qd")
        for j, qj, vj in zip(self.joints, q, qd, strict=True):
            self._c.resetJointState(self.id, j, float(qj), float(vj))
        self._resets += 1  # invalidates the cached state and dynamics
        self._int_e = np.zeros(self.dof)
        self.pre = None
        self.hold(q)

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions (n,) rad and velocities (n,) rad/s (copies)."""
        q, qd = self._state()
        return q.copy(), qd.copy()

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        # read once per physics step: the controller and the observer share it
        key = (self.sim.n_steps, self._resets)
        if self._state_key != key:
            self._q, self._qd = self.sim.joint_states(self.id, self.joints)
            self._state_key = key
        return self._q, self._qd

    def dynamics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, M, h)`` now: state (n,), mass matrix (n, n), bias ``C q̇ + g`` (n,).

        Computed once per physics step and shared by the tracking controller and the
        momentum observer (two PyBullet calls a step instead of five). Treat as read-only.
        M and h are what the robot knows: the nominal model's when one is set
        (:meth:`set_model`), else the simulated body's own.
        """
        key = (self.sim.n_steps, self._resets, self._model_version)
        if self._dyn_key != key:
            q, qd = self._state()
            model = self._model if self._model is not None else self._rigid
            if model is not None:
                self._M, self._h = model.dynamics(q, qd)
                self._dyn_key = key
                return self._q, self._qd, self._M, self._h
            ql = q.tolist()
            self._M = np.array(self._c.calculateMassMatrix(self.id, ql), float)
            self._h = np.array(
                self._c.calculateInverseDynamics(self.id, ql, qd.tolist(), self._zeros),
                float,
            )
            self._dyn_key = key
        return self._q, self._qd, self._M, self._h

    @property
    def q(self) -> np.ndarray:
        """Joint positions (n,) rad."""
        return self._state()[0].copy()

    @property
    def qd(self) -> np.ndarray:
        """Joint velocities (n,) rad/s."""
        return self._state()[1].copy()

    def link_index(self, link: str | int) -> int:
        """PyBullet link index of a link name (or pass an index through; -1 is the base)."""
        if isinstance(link, int | np.integer):
            return int(link)
        if link == self.base_name:
            return -1
        try:
            return self.link_names.index(link)
        except ValueError:
            raise KeyError(f"no link {link!r}; links are {self.link_names}") from None

    def link_name(self, index: int) -> str:
        """Name of PyBullet link ``index`` (-1: the base link)."""
        return self.base_name if index < 0 else self.link_names[index]

    def link_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """URDF link frames now: ``p_WL`` (n_links, 3) m, ``R_WL`` (n_links, 3, 3)."""
        return self.sim.link_frames(self.id, list(range(len(self.link_names))))

    def base_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """URDF base-link frame: ``p_WB`` (3,) m, ``R_WB`` (3, 3) (copies)."""
        # the base is fixed (useFixedBase): read once, not on every control step
        if self._base_frame is None:
            self._base_frame = self.sim.base_frame(self.id)
        p_WB, R_WB = self._base_frame
        return p_WB.copy(), R_WB.copy()

    # -- what the robot knows and what it does not ----------------------------------------
    def set_model(self, model) -> None:
        """Use ``model`` (anything with ``dynamics(q, qd) -> (M, h)``, e.g. a
        :class:`~touchloc.envs.model_error.NominalModel`) as the robot's knowledge of its
        dynamics in the controller and :meth:`dynamics`; None: the simulated body's own."""
        self._model = model
        self._model_version += 1

    @property
    def model(self):
        """The nominal model in use (None: the simulated body's exact dynamics)."""
        return self._model

    def set_friction(self, friction) -> None:
        """Joint friction of the simulated joints: ``friction(qd)`` (n,) N·m is subtracted
        from every command (None: none). The robot does not know it unless its model does."""
        self._friction = friction

    def set_payload(self, kg: float) -> None:
        """An unknown point mass ``kg`` at the last moving link's centre of mass (0: none)."""
        if not (np.isfinite(kg) and kg >= 0.0):
            raise ValueError(f"payload must be a finite mass >= 0 kg, got {kg}")
        if kg != self.payload:
            self._c.changeDynamics(self.id, self._payload_link,
                                   mass=self._payload_base_mass + float(kg))
            if self._rigid is not None:
                self._rigid = self._rigid.with_inertials(self._c, self.id)
            self.payload = float(kg)
            self._model_version += 1

    # -- model (PyBullet's own rigid-body model of this arm) --------------------------------
    def mass_matrix(self, q: np.ndarray | None = None) -> np.ndarray:
        """Joint-space mass matrix M(q) (n, n) kg·m²."""
        q = self.q if q is None else q
        return np.array(self._c.calculateMassMatrix(self.id, list(map(float, q))), float)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """``M(q) qdd + C(q, qd) qd + g(q)`` (n,) N·m."""
        return np.array(
            self._c.calculateInverseDynamics(
                self.id, list(map(float, q)), list(map(float, qd)), list(map(float, qdd))
            ),
            float,
        )

    def bias_torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``h = C(q, qd) qd + g(q)`` (n,) N·m."""
        return self.inverse_dynamics(q, qd, np.zeros(self.dof))

    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """``g(q)`` (n,) N·m."""
        z = np.zeros(self.dof)
        return self.inverse_dynamics(q, z, z)

    def point_jacobian(
        self,
        link: str | int,
        p_LP: np.ndarray,
        frames: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Translational Jacobian (3, n) of point P fixed in link L, ``p_LP`` (3,) m in the
        URDF link frame, given link ``frames`` = (p_WL, R_WL) from ``link_frames()`` (default:
        now). Column i is ``z_i × (p_WP − o_i)`` (revolute) or ``z_i`` (prismatic) for the
        joints between the base and L; zero for the base link.

        Not ``calculateJacobian``: PyBullet 3.2.7 returns wrong Jacobians for links whose
        URDF inertia has off-diagonal terms (rotated principal axes, e.g. our Panda), although
        its mass matrix and inverse dynamics stay consistent with the simulation.
        """
        li = self.link_index(link)
        J = np.zeros((3, self.dof))
        if li < 0:
            return J
        p_WL, R_WL = self.link_frames() if frames is None else frames
        p_WP = R_WL[li] @ np.asarray(p_LP, float) + p_WL[li]
        for i in self._chain[li]:
            child = self.joints[i]
            z_W = R_WL[child] @ self._axis_L[i]  # joint frame = child's URDF link frame
            J[:, i] = z_W if self._prismatic[i] else np.cross(z_W, p_WP - p_WL[child])
        return J

    # -- commands ---------------------------------------------------------------------------
    def set_gains(self, omega: float, zeta: float = 1.0) -> None:
        """Tracking-error dynamics ``ë + 2ζω ė + ω² e = 0`` (ω rad/s)."""
        if not (np.isfinite(omega) and omega > 0 and np.isfinite(zeta) and zeta > 0):
            raise ValueError(f"gains must be positive and finite, got omega={omega}, zeta={zeta}")
        if omega * self.sim.timestep > 0.5:
            raise ValueError(f"omega={omega} rad/s is too stiff for a {self.sim.timestep} s step")
        self.kp = float(omega) ** 2
        self.kd = 2.0 * float(zeta) * float(omega)
        self.ki = _I_FACTOR * float(omega) ** 3

    def set_torque(self, tau: np.ndarray) -> None:
        """Apply raw joint torques ``tau`` (n,) N·m from now on (clipped to effort limits)."""
        self._tau_raw = check_command(tau, self.dof, "torque command")

    def set_target(
        self,
        q: np.ndarray,
        qd: np.ndarray | None = None,
        qdd: np.ndarray | None = None,
        ramp: bool = False,
    ) -> None:
        """Track ``q`` (n,) rad, ``qd`` (n,) rad/s, ``qdd`` (n,) rad/s² by computed torque.

        Targets are clipped inside position limits and velocity limits before use. With
        ``ramp`` the position target moves on at ``qd``: the step that starts ``t`` s after this
        call tracks ``q + (t + dt) qd`` — one call per control period instead of one per step.
        """
        q = check_command(q, self.dof, "target q")
        qd = np.zeros(self.dof) if qd is None else check_command(qd, self.dof, "target qd")
        qdd = np.zeros(self.dof) if qdd is None else check_command(qdd, self.dof, "target qdd")
        qd = np.minimum(np.maximum(qd, -self._vmax), self._vmax)
        # counted in steps, not read off the float clock: the same ramp must give the same
        # targets whatever the absolute time (same-seed episodes must replay exactly)
        self._ramp_n0 = self.sim.n_steps if ramp else None
        self._target = (q if ramp else np.minimum(np.maximum(q, self._q_lo), self._q_hi), qd, qdd)
        self._tau_raw = None

    def hold(self, q: np.ndarray | None = None) -> None:
        """Hold position ``q`` (default: where the arm is)."""
        self.set_target(self.q if q is None else q)

    def control_torque(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        M: np.ndarray | None = None,
        h: np.ndarray | None = None,
    ) -> np.ndarray:
        """Torque (n,) N·m the current command asks for at state (q, qd), limits enforced.

        ``M`` (n, n) and ``h`` (n,) at (q, qd), when the caller has them, save two
        inverse-dynamics calls.

        Tracking: ``τ = M (q̈_d + α a_pd) + h`` with the PD acceleration ``a_pd`` scaled by one
        ``α ∈ [0, 1]``, the largest that keeps every torque within its effort limit and every
        velocity after the step within its limit. Scaling the whole vector (instead of
        clipping joints one by one) keeps the joints decoupled, so saturating one joint
        does not fling the light distal ones. Under a nominal model (:meth:`set_model`) the
        reference acceleration also gets integral action ``k_i ∫(q_d − q) dt``, capped, since
        the model's error would otherwise stay as a position error (DESIGN §4.7).
        """
        return self._command(q, qd, M, h, integrate=False)

    def _command(self, q: np.ndarray, qd: np.ndarray, M: np.ndarray | None,
                 h: np.ndarray | None, integrate: bool) -> np.ndarray:
        """:meth:`control_torque`; with ``integrate``, under a nominal model, also the
        integral action's step (DESIGN §4.7)."""
        emax = self._emax
        if self._tau_raw is not None:
            return np.clip(self._tau_raw, -emax, emax)
        if M is None or h is None:
            if self._model is not None:
                M, h = self._model.dynamics(q, qd)
            else:
                M = self.mass_matrix(q)
                h = self.bias_torque(q, qd)
        q_t, qd_d, qdd_d = self._target
        # the ramp's time counted in steps (see set_target)
        ramp = (-1.0 if self._ramp_n0 is None
                else (self.sim.n_steps - self._ramp_n0 + 1) * self.sim.timestep)
        # under a nominal model, integral action: what the model gets wrong is steady torque
        # the PD alone leaves as a position error (large on light joints)
        modeled = self._model is not None
        return _command_torque(q, qd, q_t, qd_d, qdd_d, ramp, self._q_lo, self._q_hi,
                               modeled, self._int_e, self.ki, self.kp * _I_CAP, M, h, self.kp,
                               self.kd, emax, self._vmax, self.sim.timestep,
                               integrate and modeled, _I_CAP * self.kp / self.ki)

    def _pre_step(self) -> None:
        q, qd, M, h = self.dynamics()
        tau = self._command(q, qd, M, h, integrate=True)
        applied = tau if self._friction is None else tau - self._friction(qd)
        # TORQUE_CONTROL lasts one stepSimulation, hence re-sent every substep (a list:
        # PyBullet converts one faster than an array)
        self._c.setJointMotorControlArray(self.id, self.joints, p.TORQUE_CONTROL,
                                          forces=applied.tolist())
        self.tau_cmd = tau
        p_WL = R_WL = None
        if self.record_link_frames:
            p_WL, R_WL = self.link_frames()
        # q and qd are this step's own arrays (a new state read replaces them, never edits)
        self.pre = PreStep(q=q, qd=qd, tau_cmd=tau, p_WL=p_WL, R_WL=R_WL, tau_applied=applied)
