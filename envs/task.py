"""The recovery task: per robot, a start, a goal and an obstacle the nominal motion must hit.

Scenario distribution (the same for every policy and baseline; a scenario is a pure function
of the episode's seed; the per-robot values, ``q_center``, ``move``, ..., are the ``task``
section of the robot's ``robot.yaml``, :class:`touchloc.meshes.TaskSpec`):

1. Start ``q_s`` uniform in ``q_center ± q_spread`` (clipped into the joint limits); goal
   ``q_g = q_s + δ`` with δ a random direction over ``move_joints`` scaled to a joint-space
   length uniform in ``move``. The nominal motion is the straight joint-space line from
   ``q_s`` to ``q_g`` on a smoothstep time law whose peak joint speed is ``nominal_speed``.
2. A target link uniform over ``target_links`` (the links the localizer can resolve), a path
   fraction ``s_hit`` uniform in [0.3, 0.7], and an obstacle: box, sphere or cylinder with
   equal probability, every dimension (edge, diameter, length) uniform in ``obstacle.size``
   (4–20 cm), random orientation (about z only with ``planar``, centred in the arm's plane).
   The obstacle is put on the leading side of the target link at ``q(s_hit)``, overlapping it
   by 20–50 % of its smallest dimension, so the link sweeps into it.
3. Verified with python-fcl before the episode: the nominal path, sampled every 1 % of its
   length, must first collide with a target link, at a path fraction in [0.1, 0.9]; the start
   and the goal must clear the obstacle by ``start_goal_clearance``; the fixed base must
   never touch it. Otherwise resample (up to ``max_attempts``, then ``RuntimeError``).

Because the obstacle is static and on the straight nominal path, re-running the nominal
motion after backing off hits it again: a recovery has to go around it.

Outcome of a control step (:meth:`RecoveryTask.outcome`): damage when the contact force is
above the robot's ``force_limit`` or a joint is at its position limit; success out of contact,
every joint within ``GOAL_TOL`` of the goal, without damage; either ends the episode. The
reward's terms and weights: :mod:`touchloc.envs.reward`.

The retreat task (:class:`RetreatTask`, the ``touchloc/<Robot>Retreat-v1`` ids) draws the same
scenarios and judges a shorter goal: from the detection, a true clearance of
``benchmark.yaml``'s ``retreat.clearance`` from the obstacle, out of contact, with no
re-contact and no damage (success ends the episode; so do a re-contact and damage); the
episode is truncated at ``retreat.max_episode_steps``. Its reward (:func:`~touchloc.envs.reward.
retreat_weights`) is made of ground truth only (clearance gained, force, re-contact, success,
damage), so it is the same under every ``localization``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import fcl
import numpy as np
from scipy.spatial.transform import Rotation

from touchloc.envs.obstacles import Box, Cylinder, Shape, Sphere, fcl_geometry, link_surfaces
from touchloc.envs.reward import RewardWeights, retreat_weights, reward_terms
from touchloc.envs.scenarios import smoothstep
from touchloc.localize.freespace import hull_halfspaces
from touchloc.localize.kinematics import forward_kinematics
from touchloc.localize.urdf import Chain
from touchloc.meshes import RobotSpec
from touchloc.meshes.benchmark import BenchmarkRules, benchmark_rules

SHAPES = ("box", "sphere", "cylinder")
#: the tasks an env can pose: recover to the goal, or retreat from the obstacle
TASKS = ("recovery", "retreat")
VERSIONS = (0, 1)
FLOOR_CLEARANCE = 0.01  # m the nominal path keeps from the floor (v1)
STRATIFIED_ATTEMPTS = 10  # v1: times task.obstacle.max_attempts for the drawn target link
GOAL_TOL = 0.05  # rad, every joint
LIMIT_TOL = 2e-3  # rad from a position limit counts as hitting it


@dataclass(frozen=True)
class Scenario:
    """One episode's task: start and goal (n,) rad, the obstacle (pose ``p_WO`` (3,) m,
    ``R_WO`` (3, 3)), the link aimed at, and what the fcl sweep predicted."""

    q_start: np.ndarray
    q_goal: np.ndarray
    duration: float  # s, nominal motion
    shape: Shape
    shape_name: str
    p_WO: np.ndarray
    R_WO: np.ndarray
    target_link: str
    first_link: str  # first link the sweep found colliding
    s_contact: float  # path fraction of the first sampled collision
    attempts: int
    #: v1: what the obstacle is (an ISO/TS 15066 body region, or "object"; "" in v0), its
    #: contact stiffness N/m and damping N·s/m (0: PyBullet's rigid contact), its force limits
    #: N (``force_limit`` for a transient contact, ``sustained_limit`` after
    #: ``transient_time``; 0: the robot's task.force_limit judged v0's way) and the nominal
    #: motion's peak joint speed rad/s
    contact_class: str = ""
    stiffness: float = 0.0
    damping: float = 0.0
    force_limit: float = 0.0
    sustained_limit: float = 0.0
    speed: float = 0.0

    def q_nominal(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Nominal (q, q̇) at time ``t`` s: smoothstep along the straight joint-space line."""
        T = self.duration
        s = min(max(t / T, 0.0), 1.0)
        d = self.q_goal - self.q_start
        ds = 6.0 * s * (1.0 - s) / T  # d smoothstep / dt
        return self.q_start + smoothstep(s) * d, ds * d


def support(shape: Shape, R_WO: np.ndarray, d_W: np.ndarray) -> float:
    """Support distance (m) of ``shape`` from its centre along unit ``d_W`` (3,)."""
    u = R_WO.T @ d_W
    if isinstance(shape, Sphere):
        return shape.radius
    if isinstance(shape, Box):
        return float(np.abs(u) @ np.asarray(shape.half_extents, float))
    if isinstance(shape, Cylinder):
        return float(shape.radius * np.hypot(u[0], u[1]) + 0.5 * shape.length * abs(u[2]))
    raise TypeError(f"unsupported obstacle shape {shape!r}")


def smallest_dimension(shape: Shape) -> float:
    if isinstance(shape, Sphere):
        return 2.0 * shape.radius
    if isinstance(shape, Box):
        return 2.0 * min(shape.half_extents)
    if isinstance(shape, Cylinder):
        return min(2.0 * shape.radius, shape.length)
    raise TypeError(f"unsupported obstacle shape {shape!r}")


class ArmGeometry:
    """The arm's collision surfaces as python-fcl convex objects (the convex hull of each
    collision piece: what PyBullet collides a moving body with), posed by link frames.

    ``fcl.Convex`` (GJK) instead of a BVH of the hull's triangles: same distances, ~100× faster.
    """

    def __init__(self, urdf, link_names: list[str]) -> None:
        surfaces = link_surfaces(urdf, link_names, hull=True)
        self.links = [n for n in link_names if n in surfaces and len(surfaces[n].faces)]
        self.meshes = {n: surfaces[n] for n in self.links}
        self.objects: dict[str, list[fcl.CollisionObject]] = {}
        self.spheres: dict[str, tuple[np.ndarray, float]] = {}  # bounding sphere, link frame
        # the same hulls as half-spaces (link frame): point-inside tests without fcl
        self.halfspaces: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        for n in self.links:
            m = surfaces[n]
            c = 0.5 * (m.vertices.min(axis=0) + m.vertices.max(axis=0))
            # a plain array: every arithmetic on a trimesh TrackedArray pays for its cache hooks
            self.spheres[n] = (np.array(c, float), float(np.linalg.norm(m.vertices - c,
                                                                         axis=1).max()))
            objs, hulls = [], []
            for piece in m.split(only_watertight=False) or [m]:
                h = piece.convex_hull
                faces = np.hstack([np.full((len(h.faces), 1), 3), h.faces]).ravel()
                geom = fcl.Convex(np.asarray(h.vertices, float), len(h.faces),
                                  faces.astype(np.int32))
                objs.append(fcl.CollisionObject(geom))
                hulls.append(h)
            self.objects[n] = objs
            self.halfspaces[n] = hull_halfspaces(hulls)
        self._poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._unplaced: set[str] = set()  # links whose fcl objects lag their pose

    def pose(self, X_WL: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """Move each link's objects to (p_WL, R_WL) (the fcl objects when next queried: a
        distance query bounds far links without them)."""
        for n in self.objects:
            p_WL, R_WL = X_WL[n]
            self._poses[n] = (np.asarray(p_WL, float), np.asarray(R_WL, float))
        self._unplaced = set(self.objects)

    def _placed(self, n: str) -> list[fcl.CollisionObject]:
        """Link ``n``'s fcl objects at its current pose."""
        objs = self.objects[n]
        if n in self._unplaced:
            p_WL, R_WL = self._poses[n]
            tf = fcl.Transform(R_WL, p_WL)
            for obj in objs:
                obj.setTransform(tf)
            self._unplaced.discard(n)
        return objs

    def colliding(self, obstacle: fcl.CollisionObject) -> list[str]:
        """Links overlapping ``obstacle`` in the current poses."""
        out = []
        for n in self.objects:
            if any(fcl.collide(o, obstacle, fcl.CollisionRequest(), fcl.CollisionResult())
                   for o in self._placed(n)):
                out.append(n)
        return out

    def distance(
        self,
        obstacle: fcl.CollisionObject,
        links: list[str] | None = None,
        p_WO: np.ndarray | None = None,
        r_obstacle: float = 0.0,
        exact_within: float = 0.15,
    ) -> float:
        """Smallest distance (m, 0 when overlapping) from ``links`` (default all) to it.

        With the obstacle's centre ``p_WO`` and bounding radius ``r_obstacle``, links whose
        bounding spheres are farther than ``exact_within`` m are bounded, not measured; if
        every link is that far, the smallest bound is returned (a lower bound, > 0.15 m).
        """
        best = np.inf
        bound = np.inf
        for n in links or self.links:
            if p_WO is not None:
                c_L, r_L = self.spheres[n]
                p_WL, R_WL = self._poses[n]
                lb = float(np.linalg.norm(R_WL @ c_L + p_WL - p_WO)) - r_L - r_obstacle
                if lb > exact_within:
                    bound = min(bound, lb)
                    continue
            for o in self._placed(n):
                d = fcl.distance(o, obstacle, fcl.DistanceRequest(), fcl.DistanceResult())
                best = min(best, max(float(d), 0.0))
        return best if best < np.inf else float(bound)


def support_radius(shape: Shape) -> float:
    """Radius (m) of the smallest centred sphere containing ``shape``."""
    if isinstance(shape, Sphere):
        return shape.radius
    if isinstance(shape, Box):
        return float(np.linalg.norm(shape.half_extents))
    if isinstance(shape, Cylinder):
        return float(np.hypot(shape.radius, 0.5 * shape.length))
    raise TypeError(f"unsupported obstacle shape {shape!r}")


@dataclass(frozen=True)
class Outcome:
    """What one control step earned: the weighted reward ``terms`` (their sum is ``reward``),
    ``success``, ``damage`` (why, or "" for none) and whether the episode ends."""

    terms: dict[str, float]
    reward: float
    success: bool
    damage: str
    terminated: bool


class RecoveryTask:
    """Samples :class:`Scenario` s for one robot (see the module docstring for the law) and
    judges each control step (:meth:`outcome`), rewarding it with ``reward_weights``."""

    def __init__(
        self,
        robot: RobotSpec,
        chain: Chain,
        lower: np.ndarray,
        upper: np.ndarray,
        has_limits: np.ndarray,
        geometry: ArmGeometry,
        base_link: str,
        obstacle_size: tuple[float, float] | None = None,
        start_goal_clearance: float | None = None,
        max_attempts: int | None = None,
        samples: int | None = None,
        reward_weights: RewardWeights | None = None,
        version: int = 0,
        difficulty: str = "nominal",
    ) -> None:
        """``robot``'s task and obstacle settings (its robot.yaml); the keywords override the
        obstacle settings. ``version`` 0 keeps the original rules; 1 is the v1 benchmark
        (``benchmark.yaml``) at ``difficulty`` ('nominal' | 'hard')."""
        if version not in VERSIONS:
            raise ValueError(f"version must be one of {VERSIONS}, got {version!r}")
        self.version = int(version)
        self.rules: BenchmarkRules | None = benchmark_rules() if version >= 1 else None
        level = None
        if self.rules is not None:
            if difficulty not in self.rules.difficulty:
                raise ValueError(f"difficulty must be one of {sorted(self.rules.difficulty)}, "
                                 f"got {difficulty!r}")
            level = self.rules.difficulty[difficulty]
        elif difficulty != "nominal":
            raise ValueError("difficulty is a v1 option; version 0 has only 'nominal'")
        self.difficulty = difficulty
        self.level = level
        ob = robot.task.obstacle
        if obstacle_size is None and level is not None and level.size is not None:
            obstacle_size = level.size
        if start_goal_clearance is None and level is not None and level.clearance is not None:
            start_goal_clearance = level.clearance
        size = ob.size if obstacle_size is None else obstacle_size
        lo, hi = (float(x) for x in size)
        if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 < lo <= hi):
            raise ValueError(f"obstacle_size must be (min, max) m with 0 < min <= max, got "
                             f"{size}")
        config = robot.task
        for link in config.target_links:
            if link not in geometry.links:
                raise ValueError(f"target link {link!r} has no collision surface")
        self.robot = robot.name
        self.config = config
        self.chain = chain
        self.geometry = geometry
        self.base_link = base_link
        self.size = (lo, hi)
        self.clearance = float(ob.start_goal_clearance if start_goal_clearance is None
                               else start_goal_clearance)
        self.max_attempts = int(ob.max_attempts if max_attempts is None else max_attempts)
        self.samples = int(ob.samples if samples is None else samples)
        self.weights = reward_weights or RewardWeights()
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        self.has_limits = np.asarray(has_limits, bool)
        n = chain.n_joints
        margin = 0.1
        self.lo = np.where(has_limits, lower + margin, -2.0 * np.pi)
        self.hi = np.where(has_limits, upper - margin, 2.0 * np.pi)
        self.q_center = np.asarray(config.q_center, float)
        self.q_spread = np.asarray(config.q_spread, float)
        if self.q_center.shape != (n,) or self.q_spread.shape != (n,):
            raise ValueError(f"robot {robot.name}: q_center/q_spread must have {n} entries")
        self._link_idx = {name: chain.link_index(name) for name in geometry.links}
        self.s_hit = (0.3, 0.7) if level is None else level.s_hit
        self.floor = config.floor if self.version >= 1 else None
        # hull vertices of the moving links (link frames): the floor test of the nominal path
        self._floor_links = [(self._link_idx[n], geometry.meshes[n].vertices)
                             for n in geometry.links if n != base_link]

    @property
    def v1(self) -> bool:
        return self.version >= 1

    # -- judging a step ---------------------------------------------------------------------
    def damage(self, force: float, q: np.ndarray) -> str:
        """Why the step at contact ``force`` N ending at ``q`` (n,) rad damaged the robot, or
        "" (force above ``force_limit`` first, then a joint at its position limit)."""
        if force > self.config.force_limit:
            return f"contact force {force:.0f} N > {self.config.force_limit} N"
        lim = self.has_limits & ((q <= self.lower + LIMIT_TOL) | (q >= self.upper - LIMIT_TOL))
        if lim.any():
            return f"joint limit at joints {np.flatnonzero(lim).tolist()}"
        return ""

    def contact_damage(self, scenario: Scenario, force: float, duration: float,
                       floor: bool = False) -> str:
        """v1: why a physics step's contact ``force`` N (the sum of its points' force
        magnitudes) after ``duration`` s of continuous contact damages, or "". Against the
        floor or an object: above the robot's ``force_limit``; against a body region: above
        its transient limit, or above its quasi-static limit once the contact has lasted
        ``transient_time`` (ISO/TS 15066)."""
        if floor:
            limit, what = self.config.force_limit, "floor"
        elif duration >= self.rules.transient_time:
            limit, what = scenario.sustained_limit, f"{scenario.contact_class}, sustained"
        else:
            limit, what = scenario.force_limit, scenario.contact_class
        if force > limit:
            return f"contact force {force:.0f} N > {limit:.0f} N ({what})"
        return ""

    def joint_damage(self, q: np.ndarray) -> str:
        """Why ``q`` (n,) rad damages (a joint at its position limit), or ""."""
        lim = self.has_limits & ((q <= self.lower + LIMIT_TOL) | (q >= self.upper - LIMIT_TOL))
        if lim.any():
            return f"joint limit at joints {np.flatnonzero(lim).tolist()}"
        return ""

    def settle_count(self, scenario: Scenario, q: np.ndarray, qd: np.ndarray,
                     in_contact: bool, count: int) -> int:
        """v1: control steps in a row ending at the goal (every joint within ``GOAL_TOL``),
        settled (every joint slower than ``settle_speed``) and out of contact: ``count + 1``
        if this step (ending at ``q``, ``qd``) is one, else 0."""
        ok = (not in_contact and np.abs(q - scenario.q_goal).max() < GOAL_TOL
              and np.abs(qd).max() < self.rules.settle_speed)
        return count + 1 if ok else 0

    def outcome(self, scenario: Scenario, q: np.ndarray, force: float, in_contact: bool,
                d_goal_before: float, clear_before: float, clear: float,
                retreat_speed: float, recontact: bool, damage: str | None = None,
                settled: bool = True) -> Outcome:
        """Judge a control step that ended at ``q`` (n,) rad with contact ``force`` N (over the
        step), ``in_contact`` or not, having started ``d_goal_before`` rad from the goal;
        clearances m before and after, the estimated ``retreat_speed`` m/s, and whether it
        touched the obstacle again after a separation (``recontact``).

        v1 passes the ``damage`` it judged at every physics step (:meth:`contact_damage`,
        :meth:`joint_damage`) and whether the arm has been ``settled`` at the goal for the
        settle time; v0 judges ``force`` against ``force_limit`` here and needs no settling."""
        if damage is None:
            damage = self.damage(force, q)
        at_goal = bool(np.abs(q - scenario.q_goal).max() < GOAL_TOL)
        success = at_goal and settled and not in_contact and not damage
        progress = 0.0 if in_contact else d_goal_before - float(
            np.linalg.norm(q - scenario.q_goal))
        terms = reward_terms(self.weights, force, clear_before, clear, retreat_speed, progress,
                             recontact, success, bool(damage))
        return Outcome(terms, float(sum(terms.values())), success, damage,
                       success or bool(damage))

    # -- pieces ----------------------------------------------------------------------------
    def _frames(self, Q: np.ndarray) -> np.ndarray:
        return forward_kinematics(self.chain, Q)  # (S, L, 4, 4)

    def _pose_at(self, X: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {n: (X[i, :3, 3], X[i, :3, :3]) for n, i in self._link_idx.items()}

    def _shape(self, rng: np.random.Generator) -> tuple[str, Shape, np.ndarray]:
        lo, hi = self.size
        kind = SHAPES[int(rng.integers(len(SHAPES)))]
        if kind == "box":
            shape: Shape = Box(tuple(0.5 * rng.uniform(lo, hi, 3)))
        elif kind == "sphere":
            shape = Sphere(0.5 * rng.uniform(lo, hi))
        else:
            shape = Cylinder(0.5 * rng.uniform(lo, hi), rng.uniform(lo, hi))
        if self.config.planar:
            R = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_matrix()
        else:
            R = Rotation.random(random_state=rng).as_matrix()
        return kind, shape, R

    def _endpoints(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        q_s = np.clip(self.q_center + rng.uniform(-1.0, 1.0, len(self.q_center)) * self.q_spread,
                      self.lo, self.hi)
        d = np.zeros_like(q_s)
        d[list(c.move_joints)] = rng.normal(size=len(c.move_joints))
        d *= rng.uniform(*c.move) / max(np.linalg.norm(d), 1e-9)
        return q_s, np.clip(q_s + d, self.lo, self.hi)

    # -- sampling --------------------------------------------------------------------------
    def sample(self, rng: np.random.Generator) -> Scenario:
        """A verified scenario; ``RuntimeError`` when none is found in ``max_attempts``."""
        reasons: dict[str, int] = {}
        c = self.config
        # v1 stratifies: the target link is drawn once and the scenario must first hit it, so
        # every target link is equally frequent however hard it is to place an obstacle on
        target = c.target_links[int(rng.integers(len(c.target_links)))] if self.v1 else None
        # a link that moves little (an elbow) is hard to place an obstacle in front of
        attempts = self.max_attempts * (STRATIFIED_ATTEMPTS if self.v1 else 1)
        for attempt in range(1, attempts + 1):
            out = self._try(rng, attempt, target)
            if isinstance(out, Scenario):
                return self._v1_draws(out, rng) if self.v1 else out
            reasons[out] = reasons.get(out, 0) + 1
        raise RuntimeError(
            f"could not place an obstacle on the nominal path of {self.robot!r} in "
            f"{attempts} attempts (obstacle size {self.size} m); rejections: {reasons}"
        )

    def _v1_draws(self, scen: Scenario, rng: np.random.Generator) -> Scenario:
        """The v1 draws of an accepted scenario: approach speed and contact class."""
        r = self.rules
        speed = self.config.nominal_speed * rng.uniform(*r.speed_scale)
        dq = np.abs(scen.q_goal - scen.q_start).max()
        if r.regions and rng.uniform() < r.human_share:
            names = sorted(r.regions)
            cls = names[int(rng.integers(len(names)))]
            k = r.regions[cls].stiffness
            sustained = r.regions[cls].force
            transient = r.transient_factor * sustained
        else:
            cls = "object"
            lo, hi = r.object_stiffness
            k = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
            sustained = transient = self.config.force_limit
        zeta = rng.uniform(*r.damping_ratio)
        return dataclasses.replace(
            scen, duration=1.5 * dq / speed, speed=float(speed), contact_class=cls,
            stiffness=float(k), damping=float(2.0 * zeta * np.sqrt(k * r.damping_mass)),
            force_limit=float(transient), sustained_limit=float(sustained))

    def _elongate(self, shape: Shape, rng: np.random.Generator) -> Shape:
        """v1 hard: one dimension of a box or cylinder stretched (capped at the max size)."""
        lo, hi = self.level.elongation
        if hi <= 1.0 or isinstance(shape, Sphere):
            return shape
        f = rng.uniform(lo, hi)
        cap = 0.5 * self.size[1]
        if isinstance(shape, Box):
            h = list(shape.half_extents)
            i = int(rng.integers(3))
            h[i] = min(h[i] * f, cap)
            return Box(tuple(h))
        return Cylinder(shape.radius, min(shape.length * f, 2.0 * cap))

    def _floor_hit(self, XS: np.ndarray) -> bool:
        """Whether a moving link comes within ``FLOOR_CLEARANCE`` of the floor in any of the
        link frames ``XS`` (S, L, 4, 4)."""
        z_min = self.floor + FLOOR_CLEARANCE
        for li, V in self._floor_links:
            z = np.einsum("sj,vj->sv", XS[:, li, 2, :3], V) + XS[:, li, 2, 3][:, None]
            if z.min() < z_min:
                return True
        return False

    def _try(self, rng: np.random.Generator, attempt: int,
             target: str | None = None) -> Scenario | str:
        c = self.config
        q_s, q_g = self._endpoints(rng)
        if np.linalg.norm(q_g - q_s) < 0.5 * c.move[0]:
            return "short motion"
        if target is None:
            target = c.target_links[int(rng.integers(len(c.target_links)))]
        s_hit = rng.uniform(*self.s_hit)
        kind, shape, R_WO = self._shape(rng)
        if self.v1:
            shape = self._elongate(shape, rng)
        li = self._link_idx[target]
        X = self._frames(np.stack([q_s + s * (q_g - q_s) for s in (s_hit, s_hit + 1e-3)]))
        mesh = self.geometry.meshes[target]
        V0 = mesh.vertices @ X[0, li, :3, :3].T + X[0, li, :3, 3]
        V1 = mesh.vertices @ X[1, li, :3, :3].T + X[1, li, :3, 3]
        u = V1 - V0
        speed = np.linalg.norm(u, axis=1)
        if speed.max() < 1e-6:
            return "target link does not move"
        d = u / np.maximum(speed, 1e-12)[:, None]
        lead = np.einsum("ij,ij->i", V0 - V0.mean(axis=0), d)
        # fast-moving vertices on the leading side: the link runs into what is put there
        ok = (speed > 0.5 * speed.max()) & (lead >= np.quantile(lead, 0.8))
        cand = np.flatnonzero(ok)
        if len(cand) == 0:
            return "no leading surface"
        i = int(cand[rng.integers(len(cand))])
        d_W = d[i]
        if c.planar:
            d_W = np.array([d_W[0], d_W[1], 0.0])
            d_W /= max(np.linalg.norm(d_W), 1e-12)
        overlap = rng.uniform(0.2, 0.5) * smallest_dimension(shape)
        p_WO = V0[i] + d_W * (support(shape, R_WO, -d_W) - overlap)
        if c.planar:
            p_WO[2] = 0.0
        obstacle = fcl.CollisionObject(fcl_geometry(shape), fcl.Transform(R_WO, p_WO))

        S = self.samples
        Q = q_s + np.linspace(0.0, 1.0, S + 1)[:, None] * (q_g - q_s)
        XS = self._frames(Q)
        if self.floor is not None and self._floor_hit(XS):
            return "path near the floor"
        # the base never moves: it must never touch the obstacle
        if self.base_link in self._link_idx:
            self.geometry.pose(self._pose_at(XS[0]))
            if self.geometry.distance(obstacle, [self.base_link]) < 0.02:
                return "touches base"
        for k, X_k in ((0, XS[0]), (S, XS[S])):
            self.geometry.pose(self._pose_at(X_k))
            if self.geometry.distance(obstacle) < self.clearance:
                return "start blocked" if k == 0 else "goal blocked"
        for k in range(1, S):
            self.geometry.pose(self._pose_at(XS[k]))
            hit = self.geometry.colliding(obstacle)
            if hit:
                s_c = k / S
                first = next((h for h in hit if h in c.target_links), hit[0])
                if first not in c.target_links or (self.v1 and first != target):
                    return "first hit on another link"
                if not 0.1 <= s_c <= 0.9:
                    return "hit too early or late"
                dq = np.abs(q_g - q_s).max()
                return Scenario(
                    q_start=q_s, q_goal=q_g, duration=1.5 * dq / c.nominal_speed,
                    shape=shape, shape_name=kind, p_WO=p_WO, R_WO=R_WO,
                    target_link=target, first_link=first, s_contact=s_c, attempts=attempt,
                )
        return "path misses"


class RetreatTask(RecoveryTask):
    """The retreat task (module docstring): :class:`RecoveryTask`'s scenarios, judged by
    the clearance reached instead of the goal. v1 only (it is judged at every physics
    step); ``retreat_clearance`` m is ``benchmark.yaml``'s ``retreat.clearance``."""

    def __init__(self, *args, reward_weights: RewardWeights | None = None,
                 version: int = 1, **kwargs) -> None:
        if version < 1:
            raise ValueError(f"the retreat task is a v1 task, got version={version!r}")
        rules = benchmark_rules().retreat
        super().__init__(*args, reward_weights=reward_weights or retreat_weights(
            rules.clearance), version=version, **kwargs)
        self.retreat_clearance = rules.clearance

    def outcome(self, scenario: Scenario, q: np.ndarray, force: float, in_contact: bool,
                d_goal_before: float, clear_before: float, clear: float,
                retreat_speed: float, recontact: bool, damage: str | None = None,
                settled: bool = True) -> Outcome:
        """Judge a control step as :meth:`RecoveryTask.outcome` does, on the retreat's goal:
        success is ``clear`` ≥ ``retreat_clearance`` m out of contact, with no damage and no
        ``recontact``; a re-contact ends the episode too. The goal, ``settled`` and
        ``retreat_speed`` play no part."""
        if damage is None:
            damage = self.damage(force, q)
        success = (clear >= self.retreat_clearance and not in_contact and not damage
                   and not recontact)
        terms = reward_terms(self.weights, force, clear_before, clear, retreat_speed, 0.0,
                             recontact, success, bool(damage))
        return Outcome(terms, float(sum(terms.values())), success, damage,
                       success or bool(damage) or bool(recontact))
