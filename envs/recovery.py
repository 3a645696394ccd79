"""Gymnasium recovery environments: a mesh arm hits an unmodeled obstacle and must recover.

Composition in the panda-gym manner: a :class:`~touchloc.envs.sim.Simulator` (one PyBullet
client per env), a :class:`~touchloc.envs.robot.Robot` (the arm, its controller and velocity
interface), a :class:`~touchloc.envs.sensing.Sensing` (what the arm feels), a
:class:`~touchloc.envs.task.RecoveryTask` (scenarios, reward, success, damage) and
:class:`RecoveryEnv`, whose ``step()`` only orchestrates them.

Timing: physics at 1 kHz; one ``step`` is one control period of ``CONTROL_DT`` = 20 ms (50 Hz,
20 substeps). Sensing: every substep the momentum observer estimates τ_d, a joint-torque
sensor model (preset ``sensor``, default the robot.yaml's) turns it into τ̂, and the chi-square
detector tests τ̂ against the sensor's ``noise_std`` (:mod:`touchloc.envs.sensing`).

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
:mod:`touchloc.localize.freespace`; ``env.unwrapped.last_hypothesis``); with ``fusion=True``
the fused estimate of the current contact instead (below); ``"oracle"`` — PyBullet's
contacts while in contact; ``"none"`` — always zero. They hold their last value after the contact
ends: the obstacle is static, so where it was touched stays true. Values are clipped into the
(finite) bounds of the observation space; a non-finite value raises ``RuntimeError`` instead of
leaking a NaN.

Fusion (``fusion=True``, estimate mode only; off by default in v0 and v1, which stay as they
were): each control step while the detector fires calls ``localizer.update(q, τ̂)`` instead of
``localize``, so the contact fields (and ``last_estimate``, ``last_hypothesis``) hold the
certified optimum over every sample of the current contact (``last_estimate.n_samples`` of
them); the contact ends once the detector has been quiet for
:data:`~touchloc.envs.fusion.QUIET_STEPS` control steps, and the next detection starts a new
fusion (``localizer.reset()``, also at every ``reset()``); a new contact sooner than that is for
the localizer's restart test (:mod:`touchloc.envs.fusion`). ``gym.make("<id>-v1",
fusion=True)``; ``touchloc evaluate --fusion``. ``RobotInfo.fusion`` tells a controller.

Action: ``Box(-1, 1, (n,))``, joint-velocity targets as a fraction of ``max_speed`` (rad/s, per
joint, at most half the URDF velocity limit); integrated into a position reference that the
arm's computed-torque controller tracks every substep. The reference never leads the arm by
more than ``MAX_LEAD`` rad (a following-error limit, as on real velocity interfaces), so
pushing into the obstacle builds force quickly but not without bound (:mod:`touchloc.envs.robot`).

Versions: ``version=1`` (the ``-v1`` ids, the benchmark) and ``version=0`` (the ``-v0`` ids,
the ideal-sensing variant, kept reproducible). What v1 changes, from ``benchmark.yaml``
(:mod:`touchloc.meshes.benchmark`; docs/DESIGN.md §7.7):

- the robot's sensor preset (``panda``: model error and friction; ``difficulty="hard"``:
  ``harsh``) instead of the exact model of the ``v0`` preset;
- compliant obstacles: each one is an ISO/TS 15066 body region or an object, with its contact
  stiffness, damping and force limits; the approach speed is drawn; the impact before
  detection counts (``impact_peak_force``, ``force_at_detection``, ``detection_delay_ms`` in
  ``info``; an impact over the limit makes the first step end in damage);
- contact judged at every physics step: the force of a step is the sum of its points' force
  magnitudes (``contact_force`` is the control step's largest), a touch after 20 ms out of
  contact is a re-contact, damage is a force over the obstacle's transient limit, or over its
  quasi-static limit after 0.5 s of contact, or over ``force_limit`` on the floor;
- success needs the arm settled at the goal (every joint slower than ``settle_speed`` for
  ``settle_time``) and out of contact; ``clean_success`` also no re-contact;
- the target link is drawn first and the scenario must hit it first (stratified); 7-DoF arms
  get a floor (``task.floor``) that the nominal path clears and the arm can hit;
- ``difficulty``: ``"nominal"`` or ``"hard"`` (larger, elongated obstacles, goals near them,
  the ``harsh`` preset).

Episode: ``reset()`` samples a scenario, tares the sensor at the start, then (default
``options={"start": "detection"}``) runs the nominal motion until the detector fires: the first
observation is the moment of detection. ``options={"start": "motion"}`` returns at the start
instead and the agent drives from there. Success: out of contact, every joint within
``GOAL_TOL`` of the goal, no damage. Terminated on success or damage: contact force (the
contact impulse over the control step / 20 ms) above the robot's ``force_limit``, or a joint
at its position limit (:meth:`~touchloc.envs.task.RecoveryTask.outcome`). Truncated by the
registered ``max_episode_steps`` (the robot.yaml's ``task.max_episode_steps``;
:func:`make_recovery` applies it for ``touchloc/Recovery-v0``). Reward terms and weights:
:mod:`touchloc.envs.reward`.

Per-robot values (task, controller, sensor preset, localizer options, camera) come from the
robot's ``robot.yaml`` (:func:`touchloc.meshes.load_robot`; ``env.unwrapped.robot_spec``).

Rendering: ``render_mode="human"`` opens a PyBullet window; without a display (Linux: neither
``DISPLAY`` nor ``WAYLAND_DISPLAY``) it raises ``RuntimeError`` at once, and an env made there
lists only ``rgb_array`` in its ``metadata``, so env checkers skip the window.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import fcl
import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit

from touchloc.envs.contacts import contact_load, contacts, net_force, summary
from touchloc.envs.fusion import ContactFusion
from touchloc.envs.observation import ObservationLayout
from touchloc.envs.obstacles import fcl_geometry, spawn
from touchloc.envs.reward import TERMS, RewardWeights
from touchloc.envs.robot import MAX_LEAD, Robot
from touchloc.envs.sensing import Sensing
from touchloc.envs.sim import Simulator, display_available
from touchloc.envs.task import (
    GOAL_TOL,
    TASKS,
    VERSIONS,
    ArmGeometry,
    RecoveryTask,
    RetreatTask,
    Scenario,
    support_radius,
)
from touchloc.localize import Localizer, RobotModel
from touchloc.localize.estimate import Estimate
from touchloc.localize.freespace import (
    TRAIL_MAX,
    TRAIL_STEP,
    free_poses,
    link_poses,
    plausible,
)
from touchloc.localize.kinematics import forward_kinematics, point_jacobian
from touchloc.localize.localizer import from_settings
from touchloc.localize.model import load_model
from touchloc.meshes import load_robot
from touchloc.meshes.benchmark import benchmark_rules

CONTROL_DT = 0.02  # s per env step (50 Hz)
CLEAR_DISTANCE = 0.02  # m of true clearance that counts as cleared in time_to_clear
FALSE_ALARM = 1e-6  # per test, detector and localizer
#: the localizer's search index in every env version so far (v0, v1): its hygiene decides
#: which faces can be answered, its trees order the search (and so the region, the evidence
#: and the choice within a family of exact fits); a new env version takes the current one
INDEX_VERSION = 3
LOCALIZATION = ("estimate", "oracle", "none")
#: whether the contact fields hold the fused estimate, per env version, unless ``fusion=`` says
#: (off in v0 and v1: their results stay reproducible)
FUSION_DEFAULT = {0: False, 1: False}
START_MODES = ("detection", "motion")
MAX_NOMINAL_RETRIES = 20
#: the v1 floor's contact (N/m, N·s/m): the stiff end of benchmark.yaml's objects, damped
#: critically for a 1 kg link (model choice)
FLOOR_STIFFNESS = 1.0e6
FLOOR_DAMPING = 2.0e3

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
    max_lead: float = MAX_LEAD  # rad the position reference may lead the arm
    sensing: str = "estimate"  # what the contact fields of the observation hold (localization)
    links: tuple[str, ...] = ()  # the base and the links, as ``arm_geometry`` takes them
    #: the robot.yaml's ``planner`` section (retreat_localized's tuning)
    planner: dict[str, Any] = field(default_factory=dict)
    #: the contact fields hold the fused estimate of the current contact (``fusion=True``)
    fusion: bool = False

    def make_localizer(self) -> Localizer:
        """A Localizer like the env's (same model, friction, noise and false-alarm rate)."""
        return make_localizer(self.urdf, self.localizer)


@dataclass
class ContactFields:
    """The contact fields of the observation: body index in the one-hot (-1: none), link
    name, point ``p_W`` (3,) m, normal ``n_W`` (3,), force N and link confidence."""

    body: int = -1
    link: str = ""
    point: np.ndarray = field(default_factory=lambda: np.zeros(3))
    normal: np.ndarray = field(default_factory=lambda: np.zeros(3))
    force: float = 0.0
    confidence: float = 0.0


@dataclass
class Episode:
    """Everything one episode changes; ``reset()`` starts a new one.

    Sensing (the last substep's reading), ground truth (PyBullet's contacts, the fcl
    clearance), contact memory shown in the observation, and the known free space
    (configurations passed with the detector quiet, ``trail``, with their link poses; brought
    up to date at control rate, from the substeps' configurations in ``quiet``).
    """

    scenario: Scenario
    obstacle: fcl.CollisionObject  # the scenario's obstacle for clearance queries
    r_obstacle: float  # m, its bounding radius
    goal_X: np.ndarray  # link poses at the goal (freespace.link_poses)
    tau: np.ndarray
    statistic: float = 0.0
    detected: bool = False
    t_first_detect: float | None = None
    n_detect: int = 0  # simulator step of the first detection
    n_motion: int = 0  # simulator step at which the motion starts (after the tare)
    contact: ContactFields = field(default_factory=ContactFields)
    true_contact: dict[str, Any] | None = None
    in_contact: bool = False
    ever_contact: bool = False
    separated: bool = False
    t_separation: float | None = None
    t_clear: float | None = None
    recontacts: int = 0
    peak_force: float = 0.0
    step_force: float = 0.0
    impulse: np.ndarray = field(default_factory=lambda: np.zeros(3))
    clear: float = 0.0
    damage: str = ""
    success: bool = False
    n_steps: int = 0
    last_estimate: Any = None
    last_hypothesis: Any = None  # the hypothesis of last_estimate shown in the observation
    free: FreeTrail | None = None
    quiet: list[np.ndarray] = field(default_factory=list)  # quiet substeps' q, not yet in trail
    # v1: contact judged at every physics step (see RecoveryEnv._judge_substep)
    n_first_contact: int | None = None  # simulator step of the first touch
    touched_link: str = ""  # the link of that touch
    contact_steps: int = 0  # physics steps of the current continuous contact
    out_steps: int = 0  # physics steps since the last touch
    substep_force: float = 0.0  # N, the last physics step's contact force
    impact_peak: float = 0.0  # N, the largest force before the policy's first action
    force_at_detection: float = 0.0  # N, at the physics step of the first detection
    any_contact: bool = False  # touched during the current control step
    recontact: bool = False  # a re-contact during the current control step
    settle: int = 0  # control steps at the goal, settled and out of contact, in a row

    @property
    def trail(self) -> list[np.ndarray]:
        """Configurations (each (n,) rad) passed with the detector quiet."""
        return [] if self.free is None else self.free.q

    @property
    def trail_X(self) -> list[np.ndarray]:
        """Their link poses (each (L, 4, 4), :func:`~touchloc.localize.freespace.link_poses`)."""
        return [] if self.free is None else self.free.X


class FreeTrail:
    """A free trail as :func:`~touchloc.localize.freespace.extend_trail` keeps it (the same
    configurations), with the link poses computed only when asked for, for every new
    configuration in one batched forward-kinematics call (which gives each the same poses as
    a call of its own). ``chain`` the localizer model's, ``frames`` link name → chain index."""

    def __init__(self, chain, frames: dict[str, int]) -> None:
        self.chain = chain
        self._links = list(frames.values())
        self.q: list[np.ndarray] = []
        self._X: list[np.ndarray] = []  # poses of q[:len(_X)]

    def extend(self, Q) -> None:
        """Keep the configurations of ``Q`` (k, n) more than ``TRAIL_STEP`` rad (max over
        joints) from the last one kept; the latest ``TRAIL_MAX``."""
        q = self.q
        for x in np.atleast_2d(np.asarray(Q, float)):
            if not q or np.abs(x - q[-1]).max() > TRAIL_STEP:
                q.append(x.copy())
        drop = len(q) - TRAIL_MAX
        if drop > 0:
            del q[:drop], self._X[:drop]

    @property
    def X(self) -> list[np.ndarray]:
        """Link poses (each (L, 4, 4)) of every configuration kept, in order."""
        new = self.q[len(self._X):]
        if new:
            X = forward_kinematics(self.chain, np.array(new))
            self._X.extend(X[:, self._links])
        return self._X


class RecoveryEnv(gym.Env):
    """Recover from an unmodeled collision (see the module docstring for every detail).

    Args: ``robot`` a shipped robot ('planar' | 'curved' | 'panda') or the path of a
    ``robot.yaml`` (:func:`touchloc.meshes.load_robot`), whose values ``sensor``, ``surface``,
    ``friction`` and ``obstacle_size`` default to; ``localization`` 'estimate' | 'oracle' |
    'none'; ``sensor`` a torque-sensor preset; ``surface`` which meshes the localizer searches
    ('collision': what PyBullet collides with); ``friction`` the localizer's μ; ``render_mode``
    'rgb_array' | 'human' (a window: needs a display, ``RuntimeError`` at once without one);
    ``reward_weights`` a :class:`RewardWeights`; ``obstacle_size`` (min, max) m of every
    obstacle dimension; ``strategy`` passed to the Localizer when given; ``width``/``height``
    of ``rgb_array`` frames; ``version`` 1 (the benchmark) or 0 (the original rules: see the
    module docstring); ``difficulty`` (v1) 'nominal' or 'hard'; ``fusion`` (``localization``
    'estimate' only) the contact fields hold the fused estimate of the current contact
    (module docstring; None: the version's default, :data:`FUSION_DEFAULT`); ``task``
    'recovery' (reach the goal) or 'retreat' (clear the obstacle:
    :class:`~touchloc.envs.task.RetreatTask`, v1 only).

    Parts: ``sim`` (:class:`Simulator`), ``robot`` (:class:`Robot`: ``arm`` and its velocity
    interface), ``sensing`` (:class:`Sensing`: τ̂ and detection each substep), ``task``
    (:class:`RecoveryTask`: scenarios, reward, success, damage), ``localizer``; the current
    episode's state is ``episode`` (:class:`Episode`).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": int(round(1 / CONTROL_DT))}

    def __init__(
        self,
        robot: str | Path = "panda",
        localization: str = "estimate",
        sensor: str | None = None,
        surface: str | None = None,
        friction: float | None = None,
        render_mode: str | None = None,
        reward_weights: RewardWeights | None = None,
        obstacle_size: tuple[float, float] | None = None,
        strategy: str | None = None,
        width: int = 480,
        height: int = 360,
        version: int = 1,
        difficulty: str = "nominal",
        fusion: bool | None = None,
        task: str = "recovery",
    ) -> None:
        self._init_kwargs = dict(
            robot=robot, localization=localization, sensor=sensor, surface=surface,
            friction=friction, render_mode=render_mode, reward_weights=reward_weights,
            obstacle_size=obstacle_size, strategy=strategy, width=width, height=height,
            version=version, difficulty=difficulty, fusion=fusion, task=task,
        )
        rs = self.robot_spec = load_robot(robot)
        if version not in VERSIONS:
            raise ValueError(f"version must be one of {VERSIONS}, got {version!r}")
        if task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {task!r}")
        if task == "retreat" and version < 1:
            raise ValueError("task='retreat' is a v1 task (it is judged at every physics "
                             f"step); got version={version!r}")
        self.task_name = task
        self.version = int(version)
        if localization not in LOCALIZATION:
            raise ValueError(f"localization must be one of {LOCALIZATION}, got {localization!r}")
        if fusion is None:
            fusion = FUSION_DEFAULT[self.version]
        if not isinstance(fusion, bool | np.bool_):
            raise ValueError(f"fusion must be True or False, got {fusion!r}")
        if fusion and localization != "estimate":
            raise ValueError("fusion=True fuses the localizer's estimates: it needs "
                             f"localization='estimate', got {localization!r}")
        self.fusion = bool(fusion)
        modes = type(self).metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:
            raise ValueError(f"render_mode must be one of {modes} or None, got {render_mode!r}")
        if not display_available():
            # what this instance can render here: env checkers then skip the window
            self.metadata = {**type(self).metadata, "render_modes": ["rgb_array"]}
        self.localization = localization
        self.render_mode = render_mode
        self._closed = False

        self.sim = Simulator(gui=render_mode == "human")
        self.robot = Robot(self.sim, rs.urdf, rs.controller.max_speed, CONTROL_DT)
        self.arm = self.robot.arm
        self.arm.set_gains(rs.controller.omega, rs.controller.zeta)
        if sensor is None and version >= 1:
            levels = benchmark_rules().difficulty
            if difficulty in levels and levels[difficulty].sensor is not None:
                sensor = levels[difficulty].sensor
        # the detector's noise model covers the approach speeds the task draws (DESIGN §4.7)
        speeds = benchmark_rules().speed_scale if version >= 1 else (1.0, 1.0)
        self.sensing = Sensing(self.arm, rs.sensor if sensor is None else sensor, FALSE_ALARM,
                               robot=rs, speed_scale=speeds)
        # the localizer's settings, once: RobotInfo hands them to controllers that localize
        lz = rs.localizer
        surface = lz.surface if surface is None else surface
        self._localizer_kw = dict(surface=surface, in_plane=lz.in_plane, edges=lz.edges,
                                  friction=lz.friction if friction is None else friction,
                                  noise_std=self.sensing.noise_std, false_alarm_rate=FALSE_ALARM,
                                  index_version=INDEX_VERSION,
                                  **({} if strategy is None else {"strategy": strategy}))
        self.model = robot_model(self.arm.urdf, surface, in_plane=lz.in_plane, edges=lz.edges)
        self.localizer = (make_localizer(self.arm.urdf, self._localizer_kw)
                          if localization == "estimate" else None)
        self.contact_fusion = ContactFusion(self.localizer) if self.fusion else None
        chain = self.model.chain
        if tuple(chain.joint_names) != tuple(self.arm.joint_names):
            raise RuntimeError(
                f"joint order differs between PyBullet {self.arm.joint_names} and the "
                f"localizer's model {chain.joint_names}"
            )
        self.geometry = arm_geometry(self.arm.urdf, [self.arm.base_name, *self.arm.link_names])
        self.task = (RetreatTask if task == "retreat" else RecoveryTask)(
            rs, chain, self.arm.lower, self.arm.upper, self.arm.has_limits,
            self.geometry, self.arm.base_name, obstacle_size=obstacle_size,
            reward_weights=reward_weights, version=version, difficulty=difficulty,
        )
        self.weights = self.task.weights  # the task's default unless reward_weights says
        self.floor: int | None = None
        if self.task.floor is not None:
            self.floor = self.sim.add_floor(self.task.floor)
            self.sim.set_compliance(self.floor, FLOOR_STIFFNESS, FLOOR_DAMPING)
            self.sim.ignore_collisions(self.floor, -1, self.arm.id, -1)  # the base stands on it
        rules = self.task.rules
        self._sep_steps = 0 if rules is None else int(round(rules.separation_time
                                                            / self.sim.timestep))
        self._settle_steps = 0 if rules is None else int(round(rules.settle_time / CONTROL_DT))

        n = self.arm.dof
        self.bodies = tuple(b.name for b in self.model.bodies)
        self._chain_index = {b.name: chain.link_index(b.name) for b in self.model.bodies}
        self._frame_of = {nm: chain.link_index(nm) for nm in self.geometry.links}

        self.obs_layout = ObservationLayout(self.arm, len(self.bodies),
                                            rs.task.max_episode_steps * CONTROL_DT,
                                            rs.task.force_limit)
        self.layout: dict[str, slice] = self.obs_layout.layout
        self.observation_space = self.obs_layout.space
        self.action_space = spaces.Box(-1.0, 1.0, (n,), dtype=np.float32)
        self.robot_info = RobotInfo(
            robot=rs.name, urdf=self.arm.urdf, dof=n, lower=self.arm.lower.copy(),
            upper=self.arm.upper.copy(), has_limits=self.arm.has_limits.copy(),
            max_speed=self.robot.max_speed.copy(), control_dt=CONTROL_DT, goal_tol=GOAL_TOL,
            layout=dict(self.layout), bodies=self.bodies,
            localizer=dict(self._localizer_kw),
            links=(self.arm.base_name, *self.arm.link_names), max_lead=self.robot.max_lead,
            sensing=localization, planner=asdict(rs.planner), fusion=self.fusion,
        )
        self._renderer = None
        self.obstacle = None  # the obstacle's body in the simulator
        self.episode: Episode | None = None
        self._ready = False

    # -- what the current episode shows ----------------------------------------------------
    @property
    def scenario(self) -> Scenario | None:
        """The current episode's scenario (None before the first reset)."""
        return None if self.episode is None else self.episode.scenario

    @property
    def true_contact(self) -> dict[str, Any] | None:
        """PyBullet's contact at the last control step that had one (link, p_W, n_W, force)."""
        return None if self.episode is None else self.episode.true_contact

    @property
    def in_contact(self) -> bool:
        """Whether the arm touched the obstacle in the last substep of the last step."""
        return self.episode is not None and self.episode.in_contact

    @property
    def last_estimate(self):
        """The localizer's Estimate at the last control step (None: not localized then)."""
        return None if self.episode is None else self.episode.last_estimate

    @property
    def last_hypothesis(self):
        """The hypothesis of ``last_estimate`` that the observation shows."""
        return None if self.episode is None else self.episode.last_hypothesis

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
        retreat = self.task_name == "retreat"
        for _ in range(MAX_NOMINAL_RETRIES):
            self._begin(self.task.sample(self.np_random))
            if start == "motion":
                break
            # the retreat starts from an impact the arm survived: one that damaged before
            # any action scores the detector, which the recovery ids do, not the policy
            if self._run_nominal() and not (retreat and self.episode.damage):
                break
        else:
            raise RuntimeError(
                f"no scenario in {MAX_NOMINAL_RETRIES} draws gave a detection"
                + (" without damage at the impact" if retreat else "")
                + "; the sensor noise model may be too pessimistic"
            )
        if self.task_name == "retreat":
            # the retreat's reward counts clearance gained from the detection on (the
            # recovery ids keep the start's clearance here, as their rollouts always have)
            self.episode.clear = self._clearance()
        self._ready = True
        obs = self._observe()
        info = self._info(dict.fromkeys(TERMS, 0.0))
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _begin(self, scen: Scenario) -> None:
        """Set up ``scen`` and tare the sensor at rest at the start (the robot does this
        before moving)."""
        if self.obstacle is not None:
            self.sim.remove_body(self.obstacle.name)
            self.obstacle = None
        self.robot.reset(scen.q_start)
        self.obstacle = spawn(self.sim, scen.shape, scen.p_WO, scen.R_WO, arms=self.arm,
                              name="obstacle")
        if scen.stiffness > 0.0:
            self.sim.set_compliance(self.obstacle.id, scen.stiffness, scen.damping)
        self.episode = Episode(
            scenario=scen,
            obstacle=fcl.CollisionObject(fcl_geometry(scen.shape),
                                         fcl.Transform(scen.R_WO, scen.p_WO)),
            r_obstacle=support_radius(scen.shape),
            goal_X=link_poses(self.model.chain, self._frame_of, scen.q_goal),
            tau=np.zeros(self.arm.dof),
            free=FreeTrail(self.model.chain, self._frame_of),
        )
        if self.contact_fusion is not None:
            self.contact_fusion.reset()
        self.sensing.reset(seed=int(self.np_random.integers(2**62)))
        self.robot.track(scen.q_start)
        for _ in range(self.sensing.tare_steps):
            self._substep()
        # the tare's own readings carry the untared bias: they are not detections
        ep = self.episode
        ep.detected = False
        ep.t_first_detect = None
        ep.statistic = 0.0
        ep.n_motion = self.sim.n_steps
        ep.clear = self._clearance()
        self._extend_trail()
        if ep.n_first_contact is not None:
            raise RuntimeError("the arm touched something while taring at the start pose")

    def _run_nominal(self) -> bool:
        """Run the nominal motion until the detector fires; False if it never does."""
        scen, ep, dt = self.episode.scenario, self.episode, self.sim.timestep
        n_total = int(np.ceil((scen.duration + 0.3) / dt))
        v1 = self.task.v1
        for k in range(n_total):
            self.robot.track(*scen.q_nominal((k + 1) * dt))
            self._substep()
            # v1: an impact over the limit before any detection starts a damaged episode
            if ep.detected or (v1 and ep.damage):
                # one more substep with link frames recorded: contacts() refer to them
                self.robot.track(*scen.q_nominal((k + 2) * dt))
                self.arm.record_link_frames = True
                self._substep()
                self.arm.record_link_frames = False
                self._update_contact()
                self.robot.follow_from_here()
                if v1:
                    ep.impact_peak = ep.peak_force
                return True
        return False

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._check_open()
        if not self._ready:
            raise RuntimeError("call reset() before step() (and again after an episode ends)")
        a = self._check_action(action)
        ep = self.episode
        q = self.arm.q
        d_goal_before = float(np.linalg.norm(q - ep.scenario.q_goal))
        clear_before, was_in_contact = ep.clear, ep.in_contact
        self.robot.command(a)
        self._control_period()
        recontact = self._update_contact(was_in_contact)
        self._update_clearance()
        q, qd = self.arm.state
        task = self.task
        if task.v1:
            if not ep.damage:
                ep.damage = task.joint_damage(q)
            ep.in_contact = ep.any_contact
            recontact = ep.recontact
            ep.settle = task.settle_count(ep.scenario, q, qd, ep.in_contact, ep.settle)
            out = task.outcome(ep.scenario, q, ep.step_force, ep.in_contact, d_goal_before,
                               clear_before, ep.clear, self._retreat_speed(q, qd), recontact,
                               damage=ep.damage, settled=ep.settle >= self._settle_steps)
        else:
            out = task.outcome(ep.scenario, q, ep.step_force, ep.in_contact, d_goal_before,
                               clear_before, ep.clear, self._retreat_speed(q, qd), recontact)
        ep.damage, ep.success = out.damage, out.success
        ep.peak_force = max(ep.peak_force, ep.step_force)
        self._ready = not out.terminated
        obs = self._observe()
        if self.render_mode == "human":
            self.render()
        return obs, out.reward, out.terminated, False, self._info(out.terms)

    def _since_detection(self) -> float:
        # from step counts, not differences of the float clock: those round differently at
        # different absolute times, and same-seed episodes must replay bit for bit
        if self.episode.t_first_detect is None:
            return 0.0
        return (self.sim.n_steps - self.episode.n_detect) * self.sim.timestep

    # -- physics and sensing ---------------------------------------------------------------
    def _control_period(self) -> None:
        """The substeps of one control step; ``step_force`` = the contact impulse over the
        step / its length: PyBullet's 1 ms rigid impact spikes scale with the solver and
        step, the momentum exchanged does not."""
        ep = self.episode
        ep.impulse = np.zeros(3)
        ep.step_force = 0.0
        ep.any_contact = ep.recontact = False
        n_sub = self.robot.n_sub
        for k in range(n_sub):
            if k == n_sub - 1:
                self.arm.record_link_frames = True  # contacts() of the last substep need them
            self._substep()
        self.arm.record_link_frames = False
        if not self.task.v1:
            ep.step_force = float(np.linalg.norm(ep.impulse)) / CONTROL_DT
        ep.n_steps += 1
        self._extend_trail()

    def _extend_trail(self) -> None:
        """The free trail, extended by the quiet substeps since the last call (in order, so
        the trail is the one a call per substep would build)."""
        ep = self.episode
        if ep.quiet:
            ep.free.extend(ep.quiet)
            ep.quiet.clear()

    def _substep(self) -> None:
        """One physics step: the reading, the free trail, the contact impulse."""
        self.sim.step()
        ep = self.episode
        r = self.sensing.read()
        ep.tau, ep.statistic, ep.detected = r.tau, r.statistic, r.detected
        if not r.detected:
            ep.quiet.append(self.arm.q)
        if self.task.v1:
            self._judge_substep()
        else:
            f = net_force(self.arm)
            if f is not None:
                ep.impulse += f * self.sim.timestep
        if r.detected and ep.t_first_detect is None:
            ep.t_first_detect = self.sim.time
            ep.n_detect = self.sim.n_steps
            ep.force_at_detection = ep.substep_force

    def _judge_substep(self) -> None:
        """v1: the physics step's contact force, touches, re-contacts and damage. A touch
        after ``separation_time`` out of contact is a re-contact; ``step_force`` is the
        largest force of the control step, ``peak_force`` of the episode."""
        ep = self.episode
        load = contact_load(self.arm, self.floor)
        F = load.force + load.floor_force
        ep.substep_force = F
        if not load.touching:
            ep.out_steps += 1
            ep.contact_steps = 0
            if (ep.ever_contact and not ep.separated and ep.out_steps >= self._sep_steps
                    and ep.t_first_detect is not None):
                ep.separated = True
                ep.t_separation = max(
                    self._since_detection() - (ep.out_steps - 1) * self.sim.timestep, 0.0)
            return
        if ep.n_first_contact is None:
            ep.n_first_contact = self.sim.n_steps
            ep.touched_link = load.link
        elif (ep.out_steps >= self._sep_steps and ep.ever_contact
              and ep.t_first_detect is not None):
            ep.recontacts += 1
            ep.recontact = True
            ep.separated = True
        ep.ever_contact = ep.any_contact = True
        ep.out_steps = 0
        ep.contact_steps += 1
        ep.step_force = max(ep.step_force, F)
        ep.peak_force = max(ep.peak_force, F)
        if not ep.damage:
            duration = (ep.contact_steps - 1) * self.sim.timestep
            ep.damage = (self.task.contact_damage(ep.scenario, load.force, duration)
                         if load.force > 0.0 else "") or (
                self.task.contact_damage(ep.scenario, load.floor_force, duration, floor=True)
                if load.floor_force > 0.0 else "")

    def _update_clearance(self) -> None:
        ep = self.episode
        ep.clear = self._clearance()
        if (ep.t_clear is None and ep.ever_contact and ep.t_first_detect is not None
                and ep.clear >= CLEAR_DISTANCE):
            ep.t_clear = self._since_detection()

    def _clearance(self) -> float:
        p_WL, R_WL = self.arm.link_frames()
        poses = {nm: (p_WL[i], R_WL[i]) for i, nm in enumerate(self.arm.link_names)}
        poses[self.arm.base_name] = self.arm.base_frame()
        self.geometry.pose(poses)
        return self.geometry.distance(self.episode.obstacle, p_WO=self.episode.scenario.p_WO,
                                      r_obstacle=self.episode.r_obstacle)

    def _update_contact(self, was_in_contact: bool = False) -> bool:
        """Ground truth and the contact fields after a control step; True on a re-contact."""
        self._extend_trail()
        ep = self.episode
        pts = contacts(self.arm)
        ep.in_contact = bool(pts)
        if pts:
            ep.true_contact = summary(pts)
        # v0 samples touches at control rate; v1 judges them every physics step instead
        recontact = False if self.task.v1 else self._sample_touch(was_in_contact)
        ep.last_estimate = None
        ep.last_hypothesis = None
        if self.localization == "oracle" and ep.in_contact:
            tc = ep.true_contact
            self._set_contact(tc["link"], tc["p_W"], tc["n_W"], tc["force"], 1.0)
        elif self.contact_fusion is not None:
            self._show_estimate(self.contact_fusion.step(self.arm.q, ep.tau, ep.detected))
        elif self.localization == "estimate" and ep.detected:
            self._show_estimate(self.localizer.localize(self.arm.q, ep.tau))
        return recontact

    def _show_estimate(self, est: Estimate | None) -> None:
        """The contact fields from ``est`` (None, or not localized: they keep their value)."""
        if est is None or not est.localized:
            return
        ep = self.episode
        # of the exact ties, the first whose obstacle side is not where the arm has been
        # without touching anything (nor at the goal)
        X = free_poses(ep.trail_X, ep.goal_X)
        b = plausible(est.hypotheses, self.geometry.halfspaces, X)[0]
        ep.last_estimate = est
        ep.last_hypothesis = b
        self._set_contact(b.link, b.point_world, b.normal_world,
                          float(np.linalg.norm(b.force_world)), b.confidence)

    def _sample_touch(self, was_in_contact: bool) -> bool:
        """v0: separation and re-contact from the control step's last substep; True on a
        re-contact."""
        ep = self.episode
        if ep.in_contact:
            recontact = ep.separated and not was_in_contact
            ep.recontacts += int(recontact)
            ep.ever_contact = True
            return recontact
        if ep.ever_contact and not ep.separated:
            ep.separated = True
            ep.t_separation = self._since_detection()
        return False

    def _set_contact(self, link: str, p_W, n_W, force: float, conf: float) -> None:
        try:
            body = self.model.body_index(link)
        except ValueError:
            body = -1  # e.g. the fixed base: no localizable body
        self.episode.contact = ContactFields(
            body=body, link=link, point=np.asarray(p_W, float).copy(),
            normal=np.asarray(n_W, float).copy(), force=float(force),
            confidence=float(conf) if np.isfinite(conf) else 0.0,
        )

    def _retreat_speed(self, q: np.ndarray, qd: np.ndarray) -> float:
        """``-n̂ · v_C`` (m/s) of the localized contact point, while the detector fires."""
        c = self.episode.contact
        if self.localization == "none" or not self.episode.detected or c.body < 0:
            return 0.0
        X = forward_kinematics(self.model.chain, q)
        J = point_jacobian(self.model.chain, X, self._chain_index[self.bodies[c.body]], c.point)
        return float(-c.normal @ (J @ qd))

    # -- observation and info --------------------------------------------------------------
    def _observe(self) -> np.ndarray:
        ep, c = self.episode, self.episode.contact
        q, qd = self.arm.state
        onehot = np.zeros(len(self.bodies))
        if c.body >= 0:
            onehot[c.body] = 1.0
        return self.obs_layout.pack(
            [q, qd, ep.tau, [float(ep.detected)], ep.scenario.q_goal, [self._since_detection()],
             onehot, c.point, c.normal, [c.force], [c.confidence]])

    def _info(self, terms: dict[str, float]) -> dict[str, Any]:
        ep = self.episode
        tc = ep.true_contact or {}
        info = {f"reward_{k}": float(v) for k, v in terms.items()}
        info.update(
            is_success=bool(ep.success),
            damage=ep.damage,
            in_contact=bool(ep.in_contact),
            detected=bool(ep.detected),
            contact_force=float(ep.step_force),
            peak_force=float(ep.peak_force),
            clearance=float(ep.clear),
            separated=bool(ep.separated),
            # -1: not separated yet (no NaN in info: NaN != NaN breaks equality checks)
            time_to_separation=-1.0 if ep.t_separation is None else float(ep.t_separation),
            # the impact bounces the link off within a step: clearing by CLEAR_DISTANCE is
            # what tells a retreat from a bounce
            time_to_clear=-1.0 if ep.t_clear is None else float(ep.t_clear),
            recontacts=int(ep.recontacts),
            true_link=str(tc.get("link", "")),
            true_point=np.array(tc.get("p_W", np.zeros(3)), float),
            est_link=ep.contact.link,
            est_point=ep.contact.point.copy(),
            q_start=np.asarray(ep.scenario.q_start, float).copy(),
            target_link=ep.scenario.target_link,
            obstacle=ep.scenario.shape_name,
        )
        if self.task.v1:
            sc = ep.scenario
            delay = (-1.0 if ep.n_first_contact is None or ep.t_first_detect is None
                     or ep.n_detect < ep.n_first_contact
                     else (ep.n_detect - ep.n_first_contact) * self.sim.timestep * 1e3)
            info.update(
                clean_success=bool(ep.success and ep.recontacts == 0),
                impact_peak_force=float(ep.impact_peak),
                force_at_detection=float(ep.force_at_detection),
                # -1: no detection, or a detection before any touch (a false alarm)
                detection_delay_ms=float(delay),
                touched_link=ep.touched_link,
                contact_class=sc.contact_class,
                obstacle_stiffness=float(sc.stiffness),
                approach_speed=float(sc.speed),
                settled_steps=int(ep.settle),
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
            self._renderer = Renderer(self.sim, asdict(self.robot_spec.camera),
                                      self._init_kwargs["width"], self._init_kwargs["height"])
        ep = self.episode
        tc = ep.true_contact if ep is not None and ep.in_contact else None
        c = ep.contact if ep is not None else ContactFields()
        est = c.point if c.body >= 0 and self.localization != "none" else None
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


def episode_steps(robot: str | Path, task: str = "recovery") -> int:
    """Control steps an episode of ``task`` on ``robot`` may last: the robot.yaml's
    ``task.max_episode_steps`` for the recovery, ``benchmark.yaml``'s
    ``retreat.max_episode_steps`` for the retreat."""
    if task == "retreat":
        return benchmark_rules().retreat.max_episode_steps
    return load_robot(robot).task.max_episode_steps


def make_recovery(robot: str | Path, **kwargs: Any) -> gym.Env:
    """Entry point of ``touchloc/Recovery-v0``/``-v1`` and ``touchloc/Retreat-v1``: a
    :class:`RecoveryEnv` of ``robot`` (a shipped name or the path of a robot.yaml; the other
    keywords are RecoveryEnv's) truncated at :func:`episode_steps` (a registration cannot
    know it in advance)."""
    env = RecoveryEnv(robot=robot, **kwargs)
    return TimeLimit(env, episode_steps(robot, env.task_name))
