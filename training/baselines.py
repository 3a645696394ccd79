"""Scripted recovery baselines behind one interface: ``reset(info=None)``, ``act(obs)``.

They see only the observation, the episode's reset ``info`` (its ``q_start``) and a
:class:`~touchloc.envs.recovery.RobotInfo` (URDF, limits, action scale, observation layout);
kinematics come from :mod:`touchloc.localize`, never from the simulator, so the same code
would drive a real robot.

- ``stop``: zero velocity.
- ``reverse``: retrace the straight path back to the start, then retry the nominal motion
  (and again after every new detection).
- ``safe_position``: return to the start and stay there (the paper's ref. [13]).
- ``reflex``: the joint-space torque reflex of De Luca, Albu-Schäffer, Haddadin and Hirzinger
  (IROS 2006): while the detector fires, move along the sensed disturbance torque,
  q̇ = ``gain`` · τ̂ (the arm complies with the push and leaves the contact); it uses τ̂ and the
  detection flag only, never the localized contact. Once the detector has been quiet for
  ``hold`` s it resumes the straight joint-space line to the goal, and reflexes again on each
  new detection.
- ``blind_detour``: no contact information at all (neither τ̂ nor the contact fields; only the
  detection flag, its own joint state, the goal and the start): on a detection it backs off
  along the reverse of the motion it was doing, then goes to the goal through a random via
  point in joint space (drawn from the episode: the same reset, the same via points), and
  retries with a new via point on each new detection, up to ``max_tries``.
- ``retreat_localized``: move the localized contact point (the estimate made at the largest
  force; with the env's ``fusion``, a fused one) along the estimated outward normal
  (backwards, away from the obstacle) through the damped pseudo-inverse of its Jacobian,
  then plan a detour to the goal around a ball tangent to the surface at every contact it
  has localized, and follow it; a new contact adds a ball and starts over. Where a link's
  few joints leave exact ties spread over its surface, it localizes τ̂ itself and adds a
  ball behind every tie that known free space allows (``hedge``, on for the planar arm). The
  planner is RRT-Connect in joint space (best of a few runs, each shortcut) with a compiled
  check of control points that cover each collision surface (their covering radius added to
  the clearance); via points are passed at full speed, slowing only near a ball. Planning
  takes milliseconds to about a second of CPU. With ``track_reference`` (on for the planar
  arm) it steers the env's position reference, replayed from its own commands, instead of
  the arm: a heavy arm lags its reference by up to ``max_lead``, and steering the arm
  overshoots every via point by that much. With ``localization="none"`` it has no contact to
  retreat from or plan around, and does ``blind_detour`` instead.
- ``retreat_oracle``: the same on an env with ``localization="oracle"``.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import asdict
from typing import Any, Protocol

import numpy as np
from numba import njit

from touchloc.envs.fusion import ContactFusion
from touchloc.envs.recovery import RobotInfo, arm_geometry, robot_model
from touchloc.localize.bodymaps import body_maps
from touchloc.localize.freespace import TRAIL_STEP, extend_trail, free_poses, link_poses, plausible
from touchloc.localize.kinematics import forward_kinematics, point_jacobian
from touchloc.meshes import PlannerSpec


def control_points(triangles: np.ndarray, spacing: float, rng: np.random.Generator,
                   max_points: int = 256, samples: int = 4000) -> tuple[np.ndarray, float]:
    """Points covering a surface: farthest-point samples of ``triangles`` (F, 3, 3) m until
    every one of ``samples`` area-weighted surface samples is within ``spacing`` m of one (or
    ``max_points`` are taken). Returns the points (P, 3) and the covering radius (m) reached:
    a ball cleared by a point by more than that radius is cleared by the whole surface (up to
    the sampling)."""
    T = np.asarray(triangles, float)
    area = 0.5 * np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    f = rng.choice(len(T), samples, p=area / area.sum())
    u, v = rng.random((2, samples))
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    S = T[f, 0] + u[:, None] * (T[f, 1] - T[f, 0]) + v[:, None] * (T[f, 2] - T[f, 0])
    S = np.vstack([T.reshape(-1, 3), S])  # the corners too: extremes of the surface
    chosen = [0]
    d = np.linalg.norm(S - S[0], axis=1)
    while len(chosen) < max_points and d.max() > spacing:
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(S - S[k], axis=1))
    return S[chosen], float(d.max())


@njit(cache=True)
def _configs_clear(Q, chain, roots, points, cover, centres, radii, stop_at_first):
    """For configurations Q (C, n): does every control point ``points`` (nb, 3, P) (body
    frames), grown by its body's covering radius ``cover`` (nb,) m, clear every ball (centres
    (m, 3) m, radii (m,) m)? Returns (C,) bool; with ``stop_at_first`` it stops at the first
    blocked configuration (the rest False)."""
    X_PJ, joint_type, axis_J, q_index, parent, child_of_joint, ancestors = chain
    nb, _, P = points.shape
    X = np.empty((nb, 4, 4))
    A = np.empty((nb, Q.shape[1], 6))
    out = np.zeros(Q.shape[0], dtype=np.bool_)
    for c in range(Q.shape[0]):
        body_maps(Q[c], X_PJ, joint_type, axis_J, q_index, parent, child_of_joint, ancestors,
                  roots, X, A)
        ok = True
        for b in range(nb):
            for p in range(P):
                w0 = X[b, 0, 3] + X[b, 0, 0] * points[b, 0, p] + X[b, 0, 1] * points[b, 1, p] \
                    + X[b, 0, 2] * points[b, 2, p]
                w1 = X[b, 1, 3] + X[b, 1, 0] * points[b, 0, p] + X[b, 1, 1] * points[b, 1, p] \
                    + X[b, 1, 2] * points[b, 2, p]
                w2 = X[b, 2, 3] + X[b, 2, 0] * points[b, 0, p] + X[b, 2, 1] * points[b, 1, p] \
                    + X[b, 2, 2] * points[b, 2, p]
                for m in range(centres.shape[0]):
                    d0 = w0 - centres[m, 0]
                    d1 = w1 - centres[m, 1]
                    d2 = w2 - centres[m, 2]
                    r = radii[m] + cover[b]
                    if d0 * d0 + d1 * d1 + d2 * d2 <= r * r:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        out[c] = ok
        if stop_at_first and not ok:
            break
    return out


def _path_time(path: list[np.ndarray]) -> float:
    """Length of a joint-space polyline in the max norm (rad): its duration at a fixed speed
    of the limiting joint."""
    P = np.asarray(path)
    return float(np.abs(np.diff(P, axis=0)).max(axis=1).sum())


#: which estimate of a contact retreat_localized keeps (its ``keep``)
KEEPS = ("force", "newest")


class Policy(Protocol):
    """Anything that can drive a recovery env (a baseline, or later an SB3 model adapter)."""

    def reset(self, info: dict[str, Any] | None = None) -> None: ...

    def act(self, obs: np.ndarray) -> np.ndarray: ...


class Baseline:
    """Common parsing of the observation and joint-space helpers."""

    #: localization mode of the env this baseline is meant for
    localization = "estimate"

    def __init__(self, robot: RobotInfo) -> None:
        self.robot = robot
        self.lo = np.where(robot.has_limits, robot.lower + 0.05, -np.inf)
        self.hi = np.where(robot.has_limits, robot.upper - 0.05, np.inf)
        self.reset()

    def reset(self, info: dict[str, Any] | None = None) -> None:
        self.q_start = None if info is None else np.asarray(info.get("q_start"), float)

    def parse(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        o = np.asarray(obs, float)
        return {k: o[s] for k, s in self.robot.layout.items()}

    def toward(self, q: np.ndarray, target: np.ndarray, speed: float = 1.0,
               gain: float = 3.0, brake: bool = True) -> np.ndarray:
        """Action moving straight (in joint space) to ``target`` at ``speed`` (fraction of
        the speed limit of the joint that limits it), slowing near it if ``brake``."""
        v = gain * (target - q)  # rad/s
        vmax = speed * self.robot.max_speed
        scale = np.max(np.abs(v) / vmax)
        if scale > 1.0 or (not brake and scale > 0.0):
            v = v / scale
        return np.clip(v / self.robot.max_speed, -1.0, 1.0).astype(np.float32)

    def act(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def sent(self, action: np.ndarray) -> None:
        """Told the action the env executes for the last observation, when a wrapper changes
        ours (stateless baselines ignore it)."""


class Stop(Baseline):
    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros(self.robot.dof, np.float32)


class SafePosition(Baseline):
    """Go back to the start on detection and stay there."""

    def reset(self, info: dict[str, Any] | None = None) -> None:
        super().reset(info)
        self.triggered = False

    def act(self, obs: np.ndarray) -> np.ndarray:
        o = self.parse(obs)
        self.triggered |= bool(o["detected"][0])
        start = o["q"] if self.q_start is None else self.q_start
        if not self.triggered:
            return self.toward(o["q"], o["goal"], speed=0.75)
        return self.toward(o["q"], start, speed=0.75)


class Reverse(Baseline):
    """Retrace to the start after each detection, then retry the nominal path."""

    def reset(self, info: dict[str, Any] | None = None) -> None:
        super().reset(info)
        self.backing = False

    def act(self, obs: np.ndarray) -> np.ndarray:
        o = self.parse(obs)
        q = o["q"]
        start = q if self.q_start is None else self.q_start
        if o["detected"][0]:
            self.backing = True
        if self.backing and np.abs(q - start).max() < 0.05:
            self.backing = False
        return self.toward(q, start if self.backing else o["goal"], speed=0.75)


class Reflex(Baseline):
    """Joint-space torque reflex (De Luca et al. 2006), then the straight line to the goal.

    A detection starts the reflex: q̇ = ``gain`` · τ̂ (rad/s, ``gain`` in rad/(s·N·m)), scaled
    down as a whole (its direction kept) where a joint would exceed ``speed`` of its speed
    limit, and never driving a joint near its limit further in. τ̂ is the external torque the
    contact exerts, so moving along it moves the touched link the way it is pushed, out of the
    contact; as the contact ends τ̂ fades and so does the motion. When the detector has been
    quiet for ``hold`` s the arm resumes the straight joint-space line to the goal at
    ``resume_speed``; a new detection starts the reflex again. Reads ``q``, ``tau``,
    ``detected`` and ``goal`` only. The defaults hold for every shipped arm (τ̂ at a detection
    is tens to hundreds of N·m, so the reflex starts at ``speed``; it slows below
    ``speed · max_speed / gain``, a few N·m); the re-approach is slower than the other
    baselines' 0.75 because the line it resumes is the one that touched (on Panda seeds
    3000-3009, not the evaluation's: as many successes, fewer damaging re-impacts).
    """

    localization = "none"  # it never reads the contact fields

    def __init__(self, robot: RobotInfo, gain: float = 0.1, speed: float = 0.5,
                 hold: float = 0.2, resume_speed: float = 0.5) -> None:
        if gain <= 0.0 or not 0.0 < speed <= 1.0 or hold < 0.0 or not 0.0 < resume_speed <= 1.0:
            raise ValueError("reflex needs gain > 0, hold >= 0 and speeds in (0, 1]; got "
                             f"gain={gain}, speed={speed}, hold={hold}, "
                             f"resume_speed={resume_speed}")
        self.gain = float(gain)
        self.speed = float(speed)
        self.hold_steps = int(round(hold / robot.control_dt))
        self.resume_speed = float(resume_speed)
        super().__init__(robot)

    def reset(self, info: dict[str, Any] | None = None) -> None:
        super().reset(info)
        self.reflexing = False
        self.quiet = 0
        self.reflexes = 0  # detections that started a reflex this episode

    def act(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, float)
        lay = self.robot.layout
        q, tau, goal = o[lay["q"]], o[lay["tau"]], o[lay["goal"]]
        detected = bool(o[lay["detected"]][0] > 0.5)
        if detected:
            if not self.reflexing:
                self.reflexes += 1
            self.reflexing, self.quiet = True, 0
        elif self.reflexing:
            self.quiet += 1
            if self.quiet > self.hold_steps:
                self.reflexing = False
        if not self.reflexing:
            return self.toward(q, goal, speed=self.resume_speed)
        qd = self.gain * tau
        scale = np.max(np.abs(qd) / (self.speed * self.robot.max_speed))
        if scale > 1.0:
            qd = qd / scale
        qd[((q < self.lo + 0.1) & (qd < 0)) | ((q > self.hi - 0.1) & (qd > 0))] = 0.0
        return np.clip(qd / self.robot.max_speed, -1.0, 1.0).astype(np.float32)


class ReflexRetreat(Reflex):
    """The torque reflex that keeps retreating: q̇ = ``gain`` · τ̂ while the detector fires
    (as :class:`Reflex`), and once it is quiet, the last reflex direction at ``speed``,
    for the rest of the episode, instead of resuming the goal (a new detection takes over
    again). The scripted retreat-task baseline that reads no contact estimate: ``q``,
    ``tau`` and ``detected`` only."""

    def reset(self, info: dict[str, Any] | None = None) -> None:
        super().reset(info)
        self.direction: np.ndarray | None = None

    def act(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, float)
        lay = self.robot.layout
        q, tau = o[lay["q"]], o[lay["tau"]]
        vmax = self.speed * self.robot.max_speed
        if o[lay["detected"]][0] > 0.5 and np.any(tau):
            qd = self.gain * tau
            self.direction = qd / np.max(np.abs(qd) / vmax)  # at speed, its direction kept
            scale = np.max(np.abs(qd) / vmax)
            if scale > 1.0:
                qd = qd / scale
        elif self.direction is not None:
            qd = self.direction.copy()
        else:
            return np.zeros(self.robot.dof, np.float32)
        qd[((q < self.lo + 0.1) & (qd < 0)) | ((q > self.hi - 0.1) & (qd > 0))] = 0.0
        return np.clip(qd / self.robot.max_speed, -1.0, 1.0).astype(np.float32)


def episode_seed(seed: int, info: dict[str, Any] | None) -> np.random.SeedSequence:
    """A seed sequence of ``seed`` and the episode (its reset ``info``'s ``q_start``): the same
    reset gives the same draws, different scenarios different ones."""
    q = None if info is None else info.get("q_start")
    key = 0 if q is None else zlib.crc32(np.ascontiguousarray(q, dtype=np.float64).tobytes())
    return np.random.SeedSequence([int(seed) & 0xFFFFFFFF, key])


class BlindDetour(Baseline):
    """Back off, then detour through a random via point, knowing nothing of the contact.

    It reads the detection flag, its joint state, the goal and the reset ``info``'s start:
    not τ̂, not the contact fields. On a detection it backs off ``backoff`` rad (the largest
    joint's travel) along the reverse of the motion it was doing (its last executed command;
    before any, the nominal motion from the start to the goal, else its joint velocity) at
    ``backoff_speed``, until it is there with the detector quiet (or after ``backoff_time``
    s with it quiet). Then it goes to the goal through a via point drawn uniformly in the box
    of half-width ``spread`` rad around the midpoint of where it is and the goal (inside the
    joint limits), at ``speed``, passing the via point without braking. Each new detection
    backs off again and draws a new via point; after ``max_tries`` detours it backs off and
    stays. The draws come from ``seed`` and the episode (:func:`episode_seed`), so a
    reset replays the same detours.
    """

    localization = "none"  # it never reads the contact fields

    def __init__(self, robot: RobotInfo, backoff: float = 0.2, backoff_speed: float = 0.5,
                 backoff_time: float = 1.0, spread: float = 1.0, speed: float = 0.75,
                 max_tries: int = 5, seed: int = 0) -> None:
        if backoff < 0.0 or spread < 0.0 or backoff_time < 0.0 or int(max_tries) < 1:
            raise ValueError("blind_detour needs backoff, spread, backoff_time >= 0 and "
                             f"max_tries >= 1; got backoff={backoff}, spread={spread}, "
                             f"backoff_time={backoff_time}, max_tries={max_tries}")
        self.backoff = float(backoff)
        self.backoff_speed = float(backoff_speed)
        self.backoff_steps = int(round(backoff_time / robot.control_dt))
        self.spread = float(spread)
        self.speed = float(speed)
        self.max_tries = int(max_tries)
        self.seed = int(seed)
        super().__init__(robot)

    def reset(self, info: dict[str, Any] | None = None) -> None:
        super().reset(info)
        self.rng = np.random.default_rng(episode_seed(self.seed, info))
        self.phase = "nominal"  # nominal | backoff | via | goal | stopped
        self.tries = 0
        self.steps = 0  # control steps in the current back-off
        self.target: np.ndarray | None = None  # back-off target
        self.via: np.ndarray | None = None
        self.motion: np.ndarray | None = None  # last executed command while heading somewhere
        self._last: np.ndarray | None = None

    def _reverse_target(self, q: np.ndarray, qd: np.ndarray, goal: np.ndarray) -> np.ndarray:
        d = self.motion
        if d is None or not np.any(d):
            d = goal - self.q_start if self.q_start is not None else qd
        size = float(np.abs(d).max())
        if size < 1e-9:
            return q.copy()
        return np.clip(q - self.backoff * d / size, self.lo, self.hi)

    def act(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, float)
        lay = self.robot.layout
        q, qd, goal = o[lay["q"]], o[lay["qd"]], o[lay["goal"]]
        detected = bool(o[lay["detected"]][0] > 0.5)
        if self._last is not None and self.phase in ("nominal", "via", "goal"):
            self.motion = self._last
        if detected and self.phase in ("nominal", "via", "goal"):
            self.tries += 1
            self.phase, self.steps = "backoff", 0
            self.target = self._reverse_target(q, qd, goal)
        if self.phase == "backoff":
            self.steps = 0 if detected else self.steps + 1
            there = np.abs(q - self.target).max() < 0.03
            if self.steps and (there or self.steps > self.backoff_steps):
                if self.tries > self.max_tries:
                    self.phase = "stopped"
                else:
                    mid = 0.5 * (q + goal)
                    self.via = np.clip(mid + self.rng.uniform(-self.spread, self.spread, len(q)),
                                       self.lo, self.hi)
                    self.phase = "via"
        if self.phase == "via" and np.abs(q - self.via).max() < 0.1:
            self.phase = "goal"
        if self.phase == "backoff":
            a = self.toward(q, self.target, speed=self.backoff_speed)
        elif self.phase == "stopped":
            a = np.zeros(self.robot.dof, np.float32)
        elif self.phase == "via":
            a = self.toward(q, self.via, speed=self.speed, brake=False)
        else:
            a = self.toward(q, goal, speed=self.speed)
        self._last = a.astype(float)
        return a

    def sent(self, action: np.ndarray) -> None:
        self._last = np.asarray(action, float)


class RetreatLocalized(Baseline):
    """Retreat along the localized normal, then detour around what was touched.

    ``radius``: m, the obstacle is modelled as a ball of this radius behind each localized
    contact point (tangent to the surface there); where ``radius``, ``follow_speed``,
    ``near_speed``, ``hedge`` or ``track_reference`` are not given, the robot's own tuning
    (its robot.yaml's ``planner`` section, ``robot.planner``);
    ``margin``: m of extra clearance required
    from the ball; ``retreat_distance``: m the contact point backs off before planning;
    ``follow_speed`` / ``near_speed``: fraction of the speed limit along the detour, and
    within ``slow_within`` m beyond a ball's margin; ``widen``: rad the RRT's sampling box
    extends beyond q and the goal, tried in turn (a planar arm must fold to pass its tip
    around what it touched: more than 1 rad away). ``hedge`` (only where the observation
    holds the estimate, ``robot.sensing``): localize τ̂ itself (the env's
    localizer, :meth:`RobotInfo.make_localizer`) and add a ball behind every exact tie of the
    estimate that known free space leaves (:func:`~touchloc.localize.freespace.plausible`; at
    most ``max_hedge``, ``hedge_spacing`` m apart): a link with few joints leaves a family of
    equally good contact points, and the detour must clear all of them.

    ``keep``: which of a contact's estimates the retreat and the ball use: ``"force"`` the one
    made at the largest force (best signal-to-noise; on a fused observation, the env's
    ``fusion``, it fuses every sample before it), ``"newest"`` the last one, placed in the
    world where its link was at the largest force (the arm pressed deepest there). The
    detector keeps firing for some steps after the arm has left the contact (the observer's
    τ̂ decays): the last estimates then fit a lagging τ̂ at a configuration that has moved on,
    which is why ``"force"`` is the default, fused or not. Where the observation is fused the
    hedge fuses τ̂ the way the env does (:class:`~touchloc.envs.fusion.ContactFusion`).
    """

    def __init__(self, robot: RobotInfo, radius: float | None = None, margin: float = 0.03,
                 retreat_distance: float = 0.05, retreat_speed: float = 0.15,
                 follow_speed: float | None = None, near_speed: float | None = None,
                 slow_within: float = 0.03, plans: int = 4, point_spacing: float = 0.02,
                 max_points: int = 192, widen: tuple[float, ...] = (1.0, np.pi),
                 hedge: bool | None = None, hedge_spacing: float = 0.08, max_hedge: int = 5,
                 track_reference: bool | None = None, keep: str = "force",
                 seed: int = 0) -> None:
        if keep not in KEEPS:
            raise ValueError(f"keep must be one of {KEEPS}, got {keep!r}")
        self.keep = keep
        tuned = {**asdict(PlannerSpec()), **robot.planner}
        # ties are the estimate's: with the true contact (or none) observed, nothing to hedge
        self.hedge = bool(tuned["hedge"] if hedge is None else hedge) and \
            robot.sensing == "estimate"
        self.track_reference = bool(tuned["track_reference"] if track_reference is None
                                    else track_reference)
        self.hedge_spacing = float(hedge_spacing)
        self.max_hedge = int(max_hedge)
        #: with the env's fusion, the hedge's own localizer fuses the contact's samples too
        self.contact_fusion: ContactFusion | None = None
        if self.hedge:
            self.localizer = robot.make_localizer()
            if robot.fusion:
                self.contact_fusion = ContactFusion(self.localizer)
            self.geometry = arm_geometry(robot.urdf, robot.links)
            ch = self.localizer.model.chain
            self._frame_of = {nm: ch.link_index(nm) for nm in self.geometry.links}
        self.radius = float(tuned["radius"] if radius is None else radius)
        self.widen = tuple(float(w) for w in widen)
        self.margin = float(margin)
        self.retreat_distance = float(retreat_distance)
        self.retreat_speed = float(retreat_speed)
        self.follow_speed = float(tuned["follow_speed"] if follow_speed is None else follow_speed)
        self.plans = int(plans)
        self.near_speed = float(tuned["near_speed"] if near_speed is None else near_speed)
        self.slow_within = float(slow_within)
        self.model = robot_model(robot.urdf, "collision")
        self.chain = self.model.chain
        self.seed = seed
        rng = np.random.default_rng(seed)
        # control points on each body's surface, in the body frame
        self.roots = [b.root for b in self.model.bodies]
        pts, cover = [], []
        for b in self.model.bodies:
            p, c = control_points(b.triangles, point_spacing, rng, max_points=max_points)
            pts.append(p)
            cover.append(c)
        P = max(len(p) for p in pts)  # pad with repeats: one array for the compiled check
        pts = [np.vstack([p, np.repeat(p[:1], P - len(p), axis=0)]) for p in pts]
        self.points_T = np.ascontiguousarray(np.stack(pts).transpose(0, 2, 1))  # (B, 3, P)
        self.cover = np.asarray(cover, float)
        self._chain_arrays = self.chain.arrays()
        self._roots_arr = np.asarray(self.roots, dtype=np.int64)
        self.body_links = [self.chain.link_index(b.name) for b in self.model.bodies]
        # without localization there is no contact to retreat from or to plan around
        self.blind = BlindDetour(robot, seed=seed) if robot.sensing == "none" else None
        super().__init__(robot)

    def reset(self, info: dict[str, Any] | None = None) -> None:
        super().reset(info)
        if self.blind is not None:
            self.blind.reset(info)
        # (contact point (3,) m, outward normal (3,), radius m): a ball tangent there
        self.balls: list[tuple[np.ndarray, np.ndarray, float]] = []
        self.stats: dict[str, Any] = {}
        self.mode = "nominal"
        self.replan = False
        self.path: list[np.ndarray] = []
        self.contact: tuple[int, np.ndarray, np.ndarray, float] | None = None
        self.p_B: np.ndarray | None = None
        self.alts: list[tuple[np.ndarray, np.ndarray]] = []  # other ties: (point, normal)
        self.q_ref: np.ndarray | None = None
        self._q_ref_before: np.ndarray | None = None
        self.trail: list[np.ndarray] = []  # configurations passed with the detector quiet
        self._trail_X: list[np.ndarray] = []  # their link poses
        self.rng = np.random.default_rng(self.seed)
        self.q_touch: np.ndarray | None = None  # q of the contact's largest-force estimate
        self._fused = None  # the hedge's fused estimate at this step (fusion only)
        if self.contact_fusion is not None:
            self.contact_fusion.reset()

    # -- kinematics ------------------------------------------------------------------------
    def _clear(self, Q: np.ndarray, shrink: float, stop_at_first: bool,
               extra: float = 0.0) -> np.ndarray:
        # a shrunk ball stays tangent to the surface at the contact point
        centres = np.array([p + shrink * r * n for p, n, r in self.balls], float).reshape(-1, 3)
        radii = np.array([shrink * r + self.margin + extra for _, _, r in self.balls], float)
        return _configs_clear(np.ascontiguousarray(Q, dtype=float), self._chain_arrays,
                              self._roots_arr, self.points_T, self.cover, centres, radii,
                              stop_at_first)

    def _free(self, Q: np.ndarray, shrink: float = 1.0) -> np.ndarray:
        """(C,) bool: every control point clears every ball by the margin."""
        if not self.balls:
            return np.ones(len(Q), bool)
        return self._clear(Q, shrink, stop_at_first=False)

    def _segment_free(self, a: np.ndarray, b: np.ndarray, shrink: float) -> bool:
        if not self.balls:
            return True
        k = max(2, int(np.ceil(np.abs(b - a).max() / 0.04)))
        Q = a + np.linspace(0.0, 1.0, k + 1)[:, None] * (b - a)
        return bool(self._clear(Q, shrink, stop_at_first=True).all())

    def _plan(self, q: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
        """Waypoints from q to goal clearing the balls: the straight segment if it is free,
        else RRT-Connect in joint space (inside the limits, around the box spanned by q and
        the goal) followed by shortcutting; the balls shrink if no path is found; [] if
        none is found at any size."""
        self.stats = {"shrink": None, "nodes": 0, "waypoints": 0}
        for shrink in (1.0, 0.75, 0.5, 0.25):
            if self._segment_free(q, goal, shrink):
                self.stats.update(shrink=shrink, waypoints=1)
                return [goal]
            # the ends may lie inside a ball's margin (the arm just left the contact; the
            # ball over-approximates the obstacle near the goal): leave / enter them through
            # the nearest free configuration, unchecked
            a, b = self._escape(q, shrink), self._escape(goal, shrink)
            if a is None or b is None:
                continue
            # RRT paths wander: keep the shortest of a few, each shortcut. Sample near q and
            # the goal first; a detour may need a big reconfiguration (a planar arm folds to
            # pass its tip around what it touched), so widen the box before shrinking a ball
            best, best_len = None, np.inf
            for widen in self.widen:
                for _ in range(self.plans):
                    path = self._rrt_connect(a, b, shrink, widen=widen)
                    if path is None:
                        break  # a failure here is not luck: widen or shrink instead
                    path = self._shortcut(path, shrink)
                    length = _path_time(path)
                    if length < best_len:
                        best, best_len = path, length
                if best is not None:
                    break
            if best is not None:
                path = ([q] if a is not q else []) + best + ([goal] if b is not goal else [])
                self.stats.update(shrink=shrink, waypoints=len(path) - 1,
                                  length=round(float(best_len), 2))
                return path[1:]
        return []

    def _escape(self, q: np.ndarray, shrink: float) -> np.ndarray | None:
        """q if it is free, else the free configuration nearest to it among random ones at
        growing joint-space distances (None if there is none within 0.4 rad)."""
        if self._free(q[None], shrink)[0]:
            return q
        for rho in (0.05, 0.1, 0.2, 0.4):
            V = np.clip(q + self.rng.uniform(-rho, rho, (64, len(q))), self.lo, self.hi)
            V = V[self._free(V, shrink)]
            if len(V):
                return V[np.argmin(np.abs(V - q).max(axis=1))]
        return None

    def _rrt_connect(self, a: np.ndarray, b: np.ndarray, shrink: float, widen: float = 1.0,
                     max_nodes: int = 3000, step: float = 0.2) -> list[np.ndarray] | None:
        """Bidirectional RRT (Kuffner & LaValle 2000) between a and b; the path (list of
        configurations from a to b) or None. Samples the box around a and b widened by
        ``widen`` rad (inside the joint limits)."""
        n = len(a)
        lo = np.maximum(np.minimum(a, b) - widen, self.lo)
        hi = np.minimum(np.maximum(a, b) + widen, self.hi)
        trees = [(np.empty((max_nodes, n)), np.empty(max_nodes, np.int64), [1]),
                 (np.empty((max_nodes, n)), np.empty(max_nodes, np.int64), [1])]
        for (V, P, _), root in zip(trees, (a, b)):
            V[0], P[0] = root, -1
        rng = self.rng

        def extend(tree, target):
            V, P, size = tree
            k = int(np.argmin(np.abs(V[:size[0]] - target).max(axis=1)))
            d = target - V[k]
            dist = np.abs(d).max()
            new = target if dist <= step else V[k] + d * (step / dist)
            if size[0] >= max_nodes or not self._segment_free(V[k], new, shrink):
                return -1, False
            V[size[0]], P[size[0]] = new, k
            size[0] += 1
            return size[0] - 1, dist <= step

        def branch(tree, k):
            V, P, _ = tree
            out = []
            while k >= 0:
                out.append(V[k].copy())
                k = P[k]
            return out

        for it in range(max_nodes):
            x = lo + rng.random(n) * (hi - lo)
            k, _ = extend(trees[0], x)
            if k >= 0:
                target = trees[0][0][k]
                while True:  # connect: greedy steps of the other tree to the new node
                    j, reached = extend(trees[1], target)
                    if j < 0:
                        break
                    if reached:
                        pa, pb = branch(trees[0], k), branch(trees[1], j)
                        path = pa[::-1] + pb[1:]
                        if it % 2:  # trees swapped: trees[0] grew from b
                            path = path[::-1]
                        self.stats["nodes"] = trees[0][2][0] + trees[1][2][0]
                        return path
            trees.reverse()
        self.stats["nodes"] = trees[0][2][0] + trees[1][2][0]
        return None

    def _shortcut(self, path: list[np.ndarray], shrink: float,
                  tries: int = 150) -> list[np.ndarray]:
        """Greedy then random shortcutting of a collision-free path (same endpoints)."""
        out = [path[0]]
        i = 0
        while i < len(path) - 1:  # from each kept node, jump to the farthest visible one
            j = len(path) - 1
            while j > i + 1 and not self._segment_free(path[i], path[j], shrink):
                j -= 1
            out.append(path[j])
            i = j
        path = out
        for _ in range(tries):
            if len(path) < 3:
                break
            i, j = sorted(self.rng.choice(len(path), 2, replace=False))
            if j - i < 2:
                continue
            s, t = self.rng.random(2)
            a = path[i] + s * (path[i + 1] - path[i])
            b = path[j - 1] + t * (path[j] - path[j - 1])
            if self._segment_free(a, b, shrink):
                path = path[:i + 1] + [a, b] + path[j:]
        return path

    # -- policy ----------------------------------------------------------------------------
    def _remember(self, o: dict[str, np.ndarray]) -> None:
        body = int(np.argmax(o["link"])) if o["link"].max() > 0.5 else -1
        if body < 0 or not np.any(o["n_W"]):
            return
        force = float(o["force"][0])
        weaker = self.contact is not None and force < self.contact[3]
        if weaker and self.keep == "force":
            return  # keep the estimate of this contact made at the largest force: best SNR
        p_W, n_W = o["p_W"].copy(), o["n_W"] / max(np.linalg.norm(o["n_W"]), 1e-9)
        X = forward_kinematics(self.chain, o["q"])[self.roots[body]]
        self.p_B = X[:3, :3].T @ (p_W - X[:3, 3])
        if weaker:
            # the newest estimate says where on the link (a fused one fuses every sample of
            # the contact before it), the configuration of the largest force where in the
            # world (the arm pressed deepest into the obstacle there)
            X0 = forward_kinematics(self.chain, self.q_touch)[self.roots[body]]
            R0 = X0[:3, :3] @ X[:3, :3].T
            p_W, n_W, force = X0[:3, :3] @ self.p_B + X0[:3, 3], R0 @ n_W, self.contact[3]
        else:
            self.q_touch = o["q"].copy()
        self.contact = (body, p_W, n_W, force)
        if self.hedge:
            self.alts = self._ties(o, p_W)

    def _nominal_trail(self, q: np.ndarray) -> list[np.ndarray]:
        """The free part of the nominal motion (the straight joint-space line from the start)
        up to q, where the episode began: configurations TRAIL_STEP apart, short of q by
        one such step (the last moments before a detection may already touch)."""
        d = np.asarray(q, float) - self.q_start
        k = int(np.abs(d).max() / TRAIL_STEP)
        return [self.q_start + (i / max(k, 1)) * d for i in range(max(k, 1))]

    def _ties(self, o: dict[str, np.ndarray], p_W: np.ndarray) -> list:
        """(point, unit normal) of the estimate's other exact ties that known free space
        leaves, ``hedge_spacing`` apart from each other and from ``p_W``; fused (the env's
        ``fusion``): the fused estimate's ties, placed where their links were at the
        configuration of the largest force, like the contact."""
        if self.contact_fusion is None:
            est = self.localizer.localize(o["q"], o["tau"], force=True)
            hyps = est.hypotheses
        else:
            hyps = [] if self._fused is None or not self._fused.localized \
                else self._fused.hypotheses
        X = free_poses(self._trail_X,
                       link_poses(self.localizer.model.chain, self._frame_of, o["goal"]))
        if self.contact_fusion is not None:
            ch = self.localizer.model.chain
            X_now, X_touch = forward_kinematics(ch, np.stack([o["q"], self.q_touch]))
        out: list[tuple[np.ndarray, np.ndarray]] = []
        for h in plausible(hyps, self.geometry.halfspaces, X):
            p = np.asarray(h.point_world, float)
            n = np.asarray(h.normal_world, float)
            if self.contact_fusion is not None:
                k = ch.link_index(h.link)
                R = X_touch[k, :3, :3] @ X_now[k, :3, :3].T
                p, n = R @ (p - X_now[k, :3, 3]) + X_touch[k, :3, 3], R @ n
            if all(np.linalg.norm(p - x) > self.hedge_spacing for x in [p_W, *(a for a, _ in out)]):
                out.append((p, n / max(float(np.linalg.norm(n)), 1e-9)))
        return out[: self.max_hedge]

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.blind is not None:
            return self.blind.act(obs)
        q = np.asarray(obs, float)[self.robot.layout["q"]]
        # the env's position reference, replayed from our own commands: it may lead the arm
        # by up to max_lead, and aiming the arm (not it) at a target overshoots by that much
        lead = self.robot.max_lead
        self.q_ref = q.copy() if self.q_ref is None else np.clip(self.q_ref, q - lead, q + lead)
        a = self._act(obs)
        self._q_ref_before = self.q_ref
        self.sent(a)
        return a

    def sent(self, action: np.ndarray) -> None:
        """The action the env executes for the last observation (a residual policy adds to
        ours): the replayed reference integrates it, clipped to the limits as the env does."""
        if self.blind is not None:
            self.blind.sent(action)
            return
        if self._q_ref_before is None:
            return  # no observation yet: nothing to integrate from
        self.q_ref = np.clip(
            self._q_ref_before + self.robot.control_dt * np.asarray(action, float)
            * self.robot.max_speed,
            np.where(self.robot.has_limits, self.robot.lower, -np.inf),
            np.where(self.robot.has_limits, self.robot.upper, np.inf))

    def _aim(self, q: np.ndarray) -> np.ndarray:
        # where the arm is headed: the reference when tracking it, else the arm itself
        return self.q_ref if self.track_reference else q

    def _act(self, obs: np.ndarray) -> np.ndarray:
        o = self.parse(obs)
        q, goal = o["q"], o["goal"]
        if self.hedge and not self.trail and self.q_start is not None:
            extend_trail(self.trail, self._trail_X, self.localizer.model.chain,
                         self._frame_of, self._nominal_trail(q), step=0.0)
        if self.contact_fusion is not None:
            self._fused = self.contact_fusion.step(q, o["tau"], bool(o["detected"][0]))
        if o["detected"][0]:
            if self.mode != "retreat":
                self.mode = "retreat"
                self.quiet = 0
                self.contact = None
                self.alts = []
            self._remember(o)
        elif self.hedge:
            extend_trail(self.trail, self._trail_X, self.localizer.model.chain,
                         self._frame_of, q)
        if self.mode == "retreat":
            if self.contact is None:
                return self.toward(q, q)  # no localization: nothing to retreat along
            body, p0, n_W, _ = self.contact
            X = forward_kinematics(self.chain, q)
            R, t = X[self.roots[body], :3, :3], X[self.roots[body], :3, 3]
            p_now = R @ self.p_B + t
            backed = float(-(p_now - p0) @ n_W)
            self.quiet = 0 if o["detected"][0] else self.quiet + 1
            # done when backed off far enough, or free for a while (a joint limit may stop
            # the retreat short of the distance)
            if self.quiet and (backed >= self.retreat_distance or self.quiet > 25):
                self.balls.append((p0, n_W, self.radius))
                self.balls.extend((p, n, self.radius) for p, n in self.alts)
                self.alts = []
                t0 = time.perf_counter()
                self.path = self._plan(q, goal)
                self.stats["plan_ms"] = round(1e3 * (time.perf_counter() - t0), 1)
                self.mode = "follow"
                # no detour from here: back the way the arm came (the nominal motion swept it
                # free), and plan again from the start; straight to the goal only without one
                self.replan = not self.path and self.q_start is not None
                if not self.path:
                    self.path = [self.q_start] if self.replan else [goal]
            else:
                J = point_jacobian(self.chain, X, self.body_links[body], p_now)
                lam = 0.05
                v = -self.retreat_speed * n_W
                qd = J.T @ np.linalg.solve(J @ J.T + lam**2 * np.eye(3), v)
                # never drive a joint that is near its limit further into it
                qd[((q < self.lo + 0.1) & (qd < 0)) | ((q > self.hi - 0.1) & (qd > 0))] = 0.0
                return np.clip(qd / self.robot.max_speed, -1.0, 1.0).astype(np.float32)
        if self.mode == "follow" and self.path:
            if self.replan and np.abs(self.path[0] - q).max() < 0.05:
                self.replan = False
                self.path = self._plan(q, goal) or [goal]
            while len(self.path) > 1 and np.abs(self.path[0] - q).max() < 0.1:
                self.path.pop(0)
            # via points are passed at full speed, except near what was touched (the ball
            # only approximates the obstacle); only the last one is braked for
            near = self.balls and not self._clear(q[None], 1.0, True, extra=self.slow_within)[0]
            return self.toward(self._aim(q), self.path[0],
                               speed=self.near_speed if near else self.follow_speed,
                               brake=len(self.path) == 1)
        return self.toward(self._aim(q), goal, speed=0.75)


class RetreatOracle(RetreatLocalized):
    localization = "oracle"


BASELINES: dict[str, type[Baseline]] = {
    "stop": Stop,
    "reverse": Reverse,
    "safe_position": SafePosition,
    "reflex": Reflex,
    "reflex_retreat": ReflexRetreat,
    "blind_detour": BlindDetour,
    "retreat_localized": RetreatLocalized,
    "retreat_oracle": RetreatOracle,
}


def make_baseline(name: str, robot: RobotInfo) -> Baseline:
    """Baseline ``name`` for a robot (``env.unwrapped.robot_info``)."""
    try:
        cls = BASELINES[name]
    except KeyError:
        raise ValueError(f"unknown baseline {name!r}; baselines are {sorted(BASELINES)}") from None
    return cls(robot)
