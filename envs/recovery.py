"""Gymnasium recovery environments: a mesh arm hits an unmodeled obstacle and must recover.

Composition in the panda-gym manner: a :class:`~touchloc.envs.sim.Simulator` (one PyBullet
client per env), an :class:`~touchloc.envs.arm.Arm`, a :class:`~touchloc.envs.task.RecoveryTask`
that samples the scenario, and :class:`RecoveryEnv` tying them to the Gymnasium API.

Timing: physics at 1 kHz; one ``step`` is one control period of ``CONTROL_DT`` = 20 ms (50 Hz,
20 substeps). Sensing: every substep the momentum observer estimates τ_d, a joint-torque
sensor model (preset ``sensor``, default ``panda``) turns it into τ̂, and the chi-square
detector tests τ̂ against the sensor's ``noise_std``.

Observation (float32, ``n`` joints, ``K`` localizable bodies of the localizer's model; slices
in ``env.unwrapped.layout``):

====================  =====  ==============================================================
name                  size   meaning (units)
====================  =====  ==============================================================
``q``                 n      joint positions (rad)
``qd``                n      joint velocities (rad/s)
``tau``               n      τ̂_d, the sensed disturbance torque (N·m)
``detected``          1      1 while the detector fires on τ̂, else 0
``goal``              n      goal joint positions (rad)
``t_detect``          1      s since the first detection of the episode (0 before it)
``link``              K      one-hot body of the localized contact (all 0: none yet)
``p_W``               3      localized contact point in world (m)
``n_W``               3      outward surface normal there (unit; points into the obstacle)
``force``             1      contact force magnitude (N)
``confidence``        1      the localizer's link confidence in [0, 1]
====================  =====  ==============================================================

The contact fields come from ``localization``: ``"estimate"`` — the Localizer on τ̂ at every control
step while the detector fires (of its hypotheses tied with the best, the first whose obstacle side
is not where the arm has been with the detector quiet, nor at the goal:
:mod:`touchloc.localize.freespace`; ``env.unwrapped.last_hypothesis``); ``"oracle"`` — PyBullet's
contacts while in contact; ``"none"`` — always zero. They hold their last value after the contact
ends: the obstacle is static, so where it was touched stays true. Values are clipped into the
(finite) bounds of the observation space; a non-finite value raises ``RuntimeError`` instead of
leaking a NaN.

Action: ``Box(-1, 1, (n,))``, joint-velocity targets as a fraction of ``max_speed`` (rad/s, per
joint, at most half the URDF velocity limit); integrated into a position reference that the
arm's computed-torque controller tracks every substep. The reference never leads the arm by
more than ``MAX_LEAD`` rad (a following-error limit, as on real velocity interfaces), so
pushing into the obstacle builds force quickly but not without bound.

Episode: ``reset()`` samples a scenario, tares the sensor at the start, then (default
``options={"start": "detection"}``) runs the nominal motion until the detector fires: the first
observation is the moment of detection. ``options={"start": "motion"}`` returns at the start
instead and the agent drives from there. Success: out of contact, every joint within
``GOAL_TOL`` of the goal, no damage. Terminated on success or damage: contact force (the
contact impulse over the control step / 20 ms) above the robot's ``force_limit``, or a joint
at its position limit. Truncated by the registered ``max_episode_steps``.
Reward terms and weights: :mod:`touchloc.envs.reward`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import fcl
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from touchloc.envs.arm import Arm
from touchloc.envs.contacts import contacts
from touchloc.envs.observer import MomentumObserver, TorqueSensor
from touchloc.envs.obstacles import fcl_geometry, spawn
from touchloc.envs.reward import TERMS, RewardWeights, reward_terms
from touchloc.envs.sim import Simulator
from touchloc.envs.task import (
    CONFIGS,
    ArmGeometry,
    RecoveryTask,
    Scenario,
    support_radius,
)
from touchloc.localize import Localizer, RobotModel
from touchloc.localize.detect import threshold
from touchloc.localize.freespace import extend_trail, free_poses, link_poses, plausible
from touchloc.localize.kinematics import forward_kinematics, point_jacobian
from touchloc.localize.localizer import from_settings
from touchloc.localize.model import load_model

CONTROL_DT = 0.02  # s per env step (50 Hz)
GOAL_TOL = 0.05  # rad, every joint
MAX_LEAD = 0.2  # rad, reference ahead of the arm at most
CLEAR_DISTANCE = 0.02  # m of true clearance that counts as cleared in time_to_clear
LIMIT_TOL = 2e-3  # rad from a position limit counts as hitting it
FALSE_ALARM = 1e-6  # per test, detector and localizer
LOCALIZATION = ("estimate", "oracle", "none")
START_MODES = ("detection", "motion")
MAX_NOMINAL_RETRIES = 20

_GEOMETRY: dict[tuple, ArmGeometry] = {}


def robot_model(urdf: Path, surface: str, in_plane: bool = False,
                edges: bool = False) -> RobotModel:
    """The localizer's model of ``urdf`` (:func:`~touchloc.localize.model.load_model`)."""
    return load_model(urdf, surface, in_plane=in_plane, edges=edges)


def make_localizer(urdf: Path, settings: dict[str, Any]) -> Localizer:
    """A Localizer from ``settings`` (:func:`touchloc.localize.localizer.from_settings`)."""
    return from_settings(urdf, settings)


def arm_geometry(urdf: Path, links: list[str] | tuple[str, ...]) -> ArmGeometry:
    """The collision geometry of ``links`` of ``urdf`` (cached per process)."""
    key = (str(urdf), tuple(links))
    if key not in _GEOMETRY:
        _GEOMETRY[key] = ArmGeometry(urdf, list(links))
    return _GEOMETRY[key]


@dataclass(frozen=True)
class RobotInfo:
    """What a controller of the real robot would know: its URDF, limits, control period, the
    action scale and the observation layout (no simulator internals)."""

    robot: str
    urdf: Path
    dof: int
    lower: np.ndarray
    upper: np.ndarray
    has_limits: np.ndarray
    max_speed: np.ndarray  # rad/s at |action| = 1
    control_dt: float
    goal_tol: float
    layout: dict[str, slice]
    bodies: tuple[str, ...]  # one-hot order: localizer body (root link) names
    #: the localizer the env runs: ``robot_model`` options (surface, in_plane, edges) and
    #: ``Localizer`` keywords (friction, noise_std, false_alarm_rate), to run it again
    localizer: dict[str, Any] = field(default_factory=dict)
    max_lead: float = 0.2  # rad the position reference may lead the arm (MAX_LEAD)
    sensing: str = "estimate"  # what the contact fields of the observation hold (localization)
    links: tuple[str, ...] = ()  # the base and the links, as ``arm_geometry`` takes them

    def make_localizer(self) -> Localizer:
        """A Localizer like the env's (same model, friction, noise and false-alarm rate)."""
        return make_localizer(self.urdf, self.localizer)


class RecoveryEnv(gym.Env):
    """Recover from an unmodeled collision (see the module docstring for every detail).

    Args: ``robot`` 'planar' | 'curved' | 'panda'; ``localization`` 'estimate' | 'oracle' |
    'none'; ``sensor`` a torque-sensor preset; ``surface`` which meshes the localizer searches
    ('collision': what PyBullet collides with); ``friction`` the localizer's μ; ``render_mode``
    'rgb_array' | 'human'; ``reward_weights`` a :class:`RewardWeights`; ``obstacle_size``
    (min, max) m of every obstacle dimension; ``strategy`` passed to the Localizer when given.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": int(round(1 / CONTROL_DT))}

    def __init__(
        self,
        robot: str = "panda",
        localization: str = "estimate",
        sensor: str = "panda",
        surface: str = "collision",
        friction: float = 0.5,
        render_mode: str | None = None,
        reward_weights: RewardWeights | None = None,
        obstacle_size: tuple[float, float] = (0.04, 0.20),
        strategy: str | None = None,
        width: int = 480,
        height: int = 360,
    ) -> None:
        self._init_kwargs = dict(
            robot=robot, localization=localization, sensor=sensor, surface=surface,
            friction=friction, render_mode=render_mode, reward_weights=reward_weights,
            obstacle_size=obstacle_size, strategy=strategy, width=width, height=height,
        )
        if robot not in CONFIGS:
            raise ValueError(f"unknown robot {robot!r}; robots are {sorted(CONFIGS)}")
        if localization not in LOCALIZATION:
            raise ValueError(f"localization must be one of {LOCALIZATION}, got {localization!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.config = CONFIGS[robot]
        self.localization = localization
        self.render_mode = render_mode
        self.weights = reward_weights or RewardWeights()
        self._closed = False

        self.sim = Simulator(gui=render_mode == "human")
        self.arm = Arm(self.sim, robot, record_link_frames=False)
        self.sensor = TorqueSensor(self.arm.dof, sensor, dt=self.sim.timestep)
        self.observer = MomentumObserver(self.arm)
        # the localizer's settings, once: RobotInfo hands them to controllers that localize
        self._localizer_kw = dict(surface=surface, in_plane=self.config.planar,
                                  edges=self.config.planar, friction=friction,
                                  noise_std=self.sensor.noise_std, false_alarm_rate=FALSE_ALARM,
                                  **({} if strategy is None else {"strategy": strategy}))
        self.model = robot_model(self.arm.urdf, surface, in_plane=self.config.planar,
                                 edges=self.config.planar)
        self.localizer = (make_localizer(self.arm.urdf, self._localizer_kw)
                          if localization == "estimate" else None)
        if self.localizer is not None:
            self._warm_up()
        chain = self.model.chain
        if tuple(chain.joint_names) != tuple(self.arm.joint_names):
            raise RuntimeError(
                f"joint order differs between PyBullet {self.arm.joint_names} and the "
                f"localizer's model {chain.joint_names}"
            )
        self.geometry = arm_geometry(self.arm.urdf, [self.arm.base_name, *self.arm.link_names])
        self.task = RecoveryTask(
            self.config, chain, self.arm.lower, self.arm.upper, self.arm.has_limits,
            self.geometry, self.arm.base_name, obstacle_size=obstacle_size,
        )

        n = self.arm.dof
        self.n_sub = int(round(CONTROL_DT / self.sim.timestep))
        vlim = np.where(self.arm.velocity_limit > 0, self.arm.velocity_limit, np.inf)
        self.max_speed = np.minimum(self.config.max_speed, 0.5 * vlim)
        self._sigma = self.sensor.noise_std
        self._threshold = threshold(n, FALSE_ALARM)
        self.bodies = tuple(b.name for b in self.model.bodies)
        self._chain_index = {b.name: chain.link_index(b.name) for b in self.model.bodies}
        self._frame_index = {nm: i for i, nm in enumerate(chain.link_names)}
        self._geom_chain = [(nm, chain.link_index(nm)) for nm in self.geometry.links]
        self._frame_of = dict(self._geom_chain)

        # observation layout and bounds
        K = len(self.bodies)
        sizes = [("q", n), ("qd", n), ("tau", n), ("detected", 1), ("goal", n),
                 ("t_detect", 1), ("link", K), ("p_W", 3), ("n_W", 3), ("force", 1),
                 ("confidence", 1)]
        self.layout: dict[str, slice] = {}
        i = 0
        for name, size in sizes:
            self.layout[name] = slice(i, i + size)
            i += size
        q_lo = np.where(self.arm.has_limits, self.arm.lower, -4.0 * np.pi)
        q_hi = np.where(self.arm.has_limits, self.arm.upper, 4.0 * np.pi)
        v = np.where(np.isfinite(vlim), 2.0 * vlim, 20.0)
        e = np.where(self.arm.effort_limit > 0, 2.0 * self.arm.effort_limit, 1e3)
        t_max = self.config.max_episode_steps * CONTROL_DT + 60.0
        reach = 4.0
        lows = [q_lo, -v, -e, [0.0], q_lo, [0.0], np.zeros(K), -reach * np.ones(3),
                -np.ones(3), [0.0], [0.0]]
        highs = [q_hi, v, e, [1.0], q_hi, [t_max], np.ones(K), reach * np.ones(3),
                 np.ones(3), [10.0 * self.config.force_limit], [1.0]]
        self._obs_low = np.concatenate(lows).astype(np.float32)
        self._obs_high = np.concatenate(highs).astype(np.float32)
        self.observation_space = spaces.Box(self._obs_low, self._obs_high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (n,), dtype=np.float32)
        self.robot_info = RobotInfo(
            robot=robot, urdf=self.arm.urdf, dof=n, lower=self.arm.lower.copy(),
            upper=self.arm.upper.copy(), has_limits=self.arm.has_limits.copy(),
            max_speed=self.max_speed.copy(), control_dt=CONTROL_DT, goal_tol=GOAL_TOL,
            layout=dict(self.layout), bodies=self.bodies,
            localizer=dict(self._localizer_kw),
            links=(self.arm.base_name, *self.arm.link_names), max_lead=MAX_LEAD,
            sensing=localization,
        )
        self._renderer = None
        self.obstacle = None
        self.scenario: Scenario | None = None
        self._ready = False

    def _warm_up(self) -> None:
        """Throwaway queries that load the compiled search and refinement now, not at the
        first contact (~60 ms once per process): a pushed face of the last body, at rest."""
        n = self.model.n_joints
        q = np.zeros(n)
        body = self.model.bodies[-1]
        XS = forward_kinematics(self.model.chain, q)
        X = XS[body.root]
        p_W = X[:3, :3] @ body.triangles[0].mean(axis=0) + X[:3, 3]
        J = point_jacobian(self.model.chain, XS, body.root, p_W)
        tau = J.T @ (-20.0 * (X[:3, :3] @ body.normals[0]))
        for t in (np.ones(n), tau):
            self.localizer.localize(q, t, force=True)
        self.localizer.reset()

    # -- episode ---------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._check_open()
        options = dict(options or {})
        start = options.pop("start", "detection")
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; known: ['start']")
        if start not in START_MODES:
            raise ValueError(f"options['start'] must be one of {START_MODES}, got {start!r}")
        for _ in range(MAX_NOMINAL_RETRIES):
            scen = self.task.sample(self.np_random)
            self._setup(scen)
            if start == "motion" or self._run_nominal():
                break
        else:
            raise RuntimeError(
                f"the nominal motion never triggered the detector in {MAX_NOMINAL_RETRIES} "
                "scenarios; the sensor noise model may be too pessimistic"
            )
        self._ready = True
        obs = self._observe()
        info = self._info(dict.fromkeys(TERMS, 0.0))
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _setup(self, scen: Scenario) -> None:
        self.scenario = scen
        if self.obstacle is not None:
            self.sim.remove_body(self.obstacle.name)
            self.obstacle = None
        self.arm.reset(scen.q_start)
        self.obstacle = spawn(self.sim, scen.shape, scen.p_WO, scen.R_WO, arms=self.arm,
                              name="obstacle")
        self._fcl_obstacle = fcl.CollisionObject(
            fcl_geometry(scen.shape), fcl.Transform(scen.R_WO, scen.p_WO)
        )
        self._r_obstacle = support_radius(scen.shape)
        self.observer.reset()
        self.sensor.reset(rng=int(self.np_random.integers(2**62)))
        self.tau = np.zeros(self.arm.dof)
        self.statistic = 0.0
        self.detected = False
        self.t_first_detect: float | None = None
        self.q_ref = np.asarray(scen.q_start, float).copy()
        # contact memory shown in the observation
        self.c_body = -1
        self.c_point = np.zeros(3)
        self.c_normal = np.zeros(3)
        self.c_force = 0.0
        self.c_conf = 0.0
        self.c_link_name = ""
        self.true_contact: dict[str, Any] | None = None
        self.in_contact = False
        self.ever_contact = False
        self.separated = False
        self.t_separation: float | None = None
        self.t_clear: float | None = None
        self.recontacts = 0
        self.peak_force = 0.0
        self.step_force = 0.0
        self._impulse = np.zeros(3)
        self.damage = ""
        self.success = False
        self.n_steps = 0
        self.last_estimate = None
        self.last_hypothesis = None  # the hypothesis of last_estimate shown in the observation
        self.trail: list[np.ndarray] = []  # configurations passed with the detector quiet
        self._trail_X: list[np.ndarray] = []  # their link poses (freespace.link_poses)
        self._goal_X = link_poses(self.model.chain, self._frame_of, scen.q_goal)
        # sensor tare at rest at the start (the robot does this before moving)
        self.arm.hold(scen.q_start)
        for _ in range(self.sensor.spec.tare_steps):
            self._substep()
        # the tare's own readings carry the untared bias: they are not detections
        self.detected = False
        self.t_first_detect = None
        self.statistic = 0.0
        self.t_motion = self.sim.time
        self._n_motion = self.sim.n_steps
        self.clear = self._clearance()

    def _run_nominal(self) -> bool:
        """Run the nominal motion until the detector fires; False if it never does."""
        scen = self.scenario
        n_total = int(np.ceil((scen.duration + 0.3) / self.sim.timestep))
        for k in range(n_total):
            q_d, qd_d = scen.q_nominal((k + 1) * self.sim.timestep)
            self.arm.set_target(q_d, qd_d)
            self._substep()
            if self.detected:
                # one more substep with link frames recorded: contacts() refer to them
                q_d, qd_d = scen.q_nominal((k + 2) * self.sim.timestep)
                self.arm.set_target(q_d, qd_d)
                self.arm.record_link_frames = True
                self._substep()
                self.arm.record_link_frames = False
                self._update_contact(first=True)
                self.q_ref = self.arm.q
                return True
        return False

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._check_open()
        if not self._ready:
            raise RuntimeError("call reset() before step() (and again after an episode ends)")
        a = self._check_action(action)
        qd_cmd = a * self.max_speed
        q = self.arm.q
        self.q_ref = np.clip(self.q_ref, q - MAX_LEAD, q + MAX_LEAD)
        lo = np.where(self.arm.has_limits, self.arm.lower, -np.inf)
        hi = np.where(self.arm.has_limits, self.arm.upper, np.inf)
        dt = self.sim.timestep
        d_goal_before = float(np.linalg.norm(q - self.scenario.q_goal))
        clear_before = self.clear
        was_in_contact = self.in_contact
        self._impulse = np.zeros(3)
        self.arm.set_target(self.q_ref, qd_cmd, ramp=True)
        self.q_ref = np.clip(self.q_ref + self.n_sub * dt * qd_cmd, lo, hi)
        for k in range(self.n_sub):
            if k == self.n_sub - 1:
                self.arm.record_link_frames = True  # contacts() of the last substep need them
            self._substep()
        self.arm.record_link_frames = False
        # contact force = impulse over the control step / its length: PyBullet's 1 ms rigid
        # impact spikes scale with the solver and step, the momentum exchanged does not
        self.step_force = float(np.linalg.norm(self._impulse)) / CONTROL_DT
        self.n_steps += 1
        recontact = self._update_contact(first=False, was_in_contact=was_in_contact)
        self.clear = self._clearance()
        if (self.t_clear is None and self.ever_contact and self.t_first_detect is not None
                and self.clear >= CLEAR_DISTANCE):
            self.t_clear = self._since_detection()
        q, qd = self.arm.state
        if self.step_force > self.config.force_limit:
            self.damage = f"contact force {self.step_force:.0f} N > {self.config.force_limit} N"
        lim = self.arm.has_limits & (
            (q <= self.arm.lower + LIMIT_TOL) | (q >= self.arm.upper - LIMIT_TOL)
        )
        if lim.any() and not self.damage:
            self.damage = f"joint limit at joints {np.flatnonzero(lim).tolist()}"
        at_goal = bool(np.abs(q - self.scenario.q_goal).max() < GOAL_TOL)
        self.success = at_goal and not self.in_contact and not self.damage
        progress = 0.0 if self.in_contact else d_goal_before - float(
            np.linalg.norm(q - self.scenario.q_goal))
        terms = reward_terms(
            self.weights, self.step_force, clear_before, self.clear,
            self._retreat_speed(q, qd), progress, recontact, self.success, bool(self.damage),
        )
        self.peak_force = max(self.peak_force, self.step_force)
        terminated = self.success or bool(self.damage)
        if terminated:
            self._ready = False
        obs = self._observe()
        if self.render_mode == "human":
            self.render()
        return obs, float(sum(terms.values())), terminated, False, self._info(terms)

    def _since_detection(self) -> float:
        # from step counts, not differences of the float clock: those round differently at
        # different absolute times, and same-seed episodes must replay bit for bit
        if self.t_first_detect is None:
            return 0.0
        return (self.sim.n_steps - self._n_detect) * self.sim.timestep

    # -- physics and sensing ---------------------------------------------------------------
    def _substep(self) -> list:
        self.sim.step()
        tau_hat = self.observer.update()
        self.tau = self.sensor.read(tau_hat)
        w = self.tau / self._sigma
        self.statistic = float(w @ w)
        self.detected = self.statistic > self._threshold
        if not self.detected:
            extend_trail(self.trail, self._trail_X, self.model.chain, self._frame_of,
                         self.arm._state()[0])
        if self.detected and self.t_first_detect is None:
            self.t_first_detect = self.sim.time
            self._n_detect = self.sim.n_steps
        return self._substep_force()

    def _substep_force(self, cps: list | None = None) -> list:
        """Adds the net contact force on the arm in the substep just taken × dt to the impulse."""
        if cps is None:
            cps = self.sim.client.getContactPoints(bodyA=self.arm.id)
        if cps:
            f = np.zeros(3)
            for cp in cps:
                if cp[1] == cp[2]:
                    continue
                s = 1.0 if cp[1] == self.arm.id else -1.0
                f += s * (cp[9] * np.asarray(cp[7]) + cp[10] * np.asarray(cp[11])
                          + cp[12] * np.asarray(cp[13]))
            self._impulse += f * self.sim.timestep
        return cps

    def _clearance(self) -> float:
        p_WL, R_WL = self.arm.link_frames()
        poses = {nm: (p_WL[i], R_WL[i]) for i, nm in enumerate(self.arm.link_names)}
        poses[self.arm.base_name] = self.arm.base_frame()
        self.geometry.pose(poses)
        return self.geometry.distance(self._fcl_obstacle, p_WO=self.scenario.p_WO,
                                      r_obstacle=self._r_obstacle)

    def _update_contact(self, first: bool, was_in_contact: bool = False) -> bool:
        """Ground truth and the contact fields after a control step; True on a re-contact."""
        pts = contacts(self.arm)
        self.in_contact = bool(pts)
        if pts:
            f = np.array([p.f_W for p in pts])
            mag = np.linalg.norm(f, axis=1)
            w = mag / max(mag.sum(), 1e-12)
            top = pts[int(np.argmax(mag))]
            nrm = (w[:, None] * np.array([p.normal_W for p in pts])).sum(axis=0)
            self.true_contact = dict(
                link=top.link, p_W=(w[:, None] * np.array([p.p_WC for p in pts])).sum(axis=0),
                n_W=nrm / max(np.linalg.norm(nrm), 1e-12), force=float(np.linalg.norm(f.sum(0))),
            )
        recontact = False
        if self.in_contact:
            if self.separated and not was_in_contact:
                self.recontacts += 1
                recontact = True
            self.ever_contact = True
        elif self.ever_contact and not self.separated:
            self.separated = True
            self.t_separation = self._since_detection()
        self.last_estimate = None
        self.last_hypothesis = None
        if self.localization == "oracle" and self.in_contact:
            tc = self.true_contact
            self._set_contact(tc["link"], tc["p_W"], tc["n_W"], tc["force"], 1.0)
        elif self.localization == "estimate" and self.detected:
            est = self.localizer.localize(self.arm.q, self.tau)
            if est.localized:
                # of the exact ties, the first whose obstacle side is not where the arm has
                # been without touching anything (nor at the goal)
                X = free_poses(self._trail_X, self._goal_X)
                b = plausible(est.hypotheses, self.geometry.halfspaces, X)[0]
                self.last_estimate = est
                self.last_hypothesis = b
                self._set_contact(b.link, b.point_world, b.normal_world,
                                  float(np.linalg.norm(b.force_world)), b.confidence)
        return recontact

    def _set_contact(self, link: str, p_W, n_W, force: float, conf: float) -> None:
        try:
            self.c_body = self.model.body_index(link)
        except ValueError:
            self.c_body = -1  # e.g. the fixed base: no localizable body
        self.c_link_name = link
        self.c_point = np.asarray(p_W, float).copy()
        self.c_normal = np.asarray(n_W, float).copy()
        self.c_force = float(force)
        self.c_conf = float(conf) if np.isfinite(conf) else 0.0

    def _retreat_speed(self, q: np.ndarray, qd: np.ndarray) -> float:
        """``-n̂ · v_C`` (m/s) of the localized contact point, while the detector fires."""
        if self.localization == "none" or not self.detected or self.c_body < 0:
            return 0.0
        X = forward_kinematics(self.model.chain, q)
        J = point_jacobian(self.model.chain, X, self._chain_index[self.bodies[self.c_body]],
                           self.c_point)
        return float(-self.c_normal @ (J @ qd))

    # -- observation and info --------------------------------------------------------------
    def _observe(self) -> np.ndarray:
        q, qd = self.arm.state
        onehot = np.zeros(len(self.bodies))
        if self.c_body >= 0:
            onehot[self.c_body] = 1.0
        t_det = self._since_detection()
        parts = [q, qd, self.tau, [float(self.detected)], self.scenario.q_goal, [t_det], onehot,
                 self.c_point, self.c_normal, [self.c_force], [self.c_conf]]
        obs = np.concatenate([np.asarray(p, float).ravel() for p in parts])
        if not np.all(np.isfinite(obs)):
            bad = [k for k, s in self.layout.items() if not np.all(np.isfinite(obs[s]))]
            raise RuntimeError(f"non-finite observation in {bad}: the simulation diverged")
        return np.clip(obs.astype(np.float32), self._obs_low, self._obs_high)

    def _info(self, terms: dict[str, float]) -> dict[str, Any]:
        tc = self.true_contact or {}
        info = {f"reward_{k}": float(v) for k, v in terms.items()}
        info.update(
            is_success=bool(self.success),
            damage=self.damage,
            in_contact=bool(self.in_contact),
            detected=bool(self.detected),
            contact_force=float(self.step_force),
            peak_force=float(self.peak_force),
            clearance=float(self.clear),
            separated=bool(self.separated),
            # -1: not separated yet (no NaN in info: NaN != NaN breaks equality checks)
            time_to_separation=-1.0 if self.t_separation is None else float(self.t_separation),
            # the impact bounces the link off within a step: clearing by CLEAR_DISTANCE is
            # what tells a retreat from a bounce
            time_to_clear=-1.0 if self.t_clear is None else float(self.t_clear),
            recontacts=int(self.recontacts),
            true_link=str(tc.get("link", "")),
            true_point=np.array(tc.get("p_W", np.zeros(3)), float),
            est_link=self.c_link_name,
            est_point=self.c_point.copy(),
            q_start=np.asarray(self.scenario.q_start, float).copy(),
            target_link=self.scenario.target_link,
            obstacle=self.scenario.shape_name,
        )
        return info

    # -- checks ----------------------------------------------------------------------------
    def _check_action(self, action: Any) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError) as e:
            raise ValueError(f"action must be numeric, got {action!r}: {e}") from e
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action has non-finite entries at {np.flatnonzero(~np.isfinite(a))}")
        if np.any(np.abs(a) > 1.0 + 1e-6):
            raise ValueError(f"action must lie in [-1, 1], got max |a| = {np.abs(a).max():.3g}")
        return np.clip(a, -1.0, 1.0)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("environment is closed")

    # -- rendering and lifetime ------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to make")
            return None
        self._check_open()
        from touchloc.envs.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.sim, self.config.camera, self._init_kwargs["width"],
                                      self._init_kwargs["height"])
        tc = self.true_contact if self.in_contact else None
        est = self.c_point if self.c_body >= 0 and self.localization != "none" else None
        self._renderer.mark(est, None if tc is None else tc["p_W"])
        if self.render_mode == "rgb_array":
            return self._renderer.rgb()
        return None

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._ready = False
        self.sim.close()

    def __getstate__(self) -> dict[str, Any]:
        # A PyBullet client cannot be pickled: a pickled env is rebuilt from its arguments
        # with the same random generator state, and must be reset before stepping.
        state = {"kwargs": self._init_kwargs}
        if self._np_random is not None:
            state["np_random"] = self._np_random.bit_generator.state
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state["kwargs"])
        if "np_random" in state:
            rng = np.random.Generator(np.random.PCG64())
            rng.bit_generator.state = state["np_random"]
            self._np_random = rng
