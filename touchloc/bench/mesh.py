"""Contact localization on mesh arms, per strategy (``touchloc bench mesh``).

Random single contacts (a body chosen uniformly, a face by area among its searchable faces, a
uniform point on it, a force of 10–30 N uniform inside the friction cone, μ = 0.5, q uniform
within the joint limits), τ = Jᵀf from the model plus Gaussian noise. Prints, per true link,
correct-link % of the answer (``est.best``, per the localizer's ``select``) and of the
minimum-residual face (``est.optimum``), the share of trials lost beyond any ranking by
residual (``lost%``: the answer is on a wrong link and fits τ better than the true point can,
with any force), position error median/p90 (mm), the share of answers within 5 % of the true
link's length of the truth (``in5%``; a link's length is the extent of its mesh along its
principal axis, :func:`link_lengths`), region coverage
(true face inside ``est.region``, cells and unresolved clusters included) and size (faces
certified under the threshold, faces possible under); per strategy latency median/p99, NNLS
solves and the agreement of hierarchical with brute force (optimum residuals of the relaxed
fit, and the answers after the single-point refinement); and a scaling
table over the same links remeshed (midpoint subdivision of the collision meshes) to
~1k/10k/100k faces. Each strategy is timed in a pass of its own over the same trials
(``--interleave``: all strategies per trial, so that each query runs after the others' cache
traffic; the answers are the same either way).

Streamed rows (``--stream K``: ``hierarchical-streamK``, ``brute-force-streamK``,
``particle-streamK``): each trial's contact persists while the arm moves. From the trial's
q0 the arm moves in a straight line along a random joint direction, by a total motion drawn
uniformly in ``--stream-motion`` (default 0.02–0.1 rad, the max-abs joint change from the
first sample to the last) spread evenly over the K samples; the contact point, its face and
the force direction stay fixed in the touched body's frame (the single-shot trial's, inside
the friction cone), the force magnitude varies smoothly by a factor in [0.5, 1.5], and each
τ_s = J_s(p)ᵀ f_s gets fresh noise σ (:func:`stream_contact`,
:data:`touchloc.bench.motion.STREAM_MOTION_DOC`). Each strategy is fed the same K samples
through ``loc.update`` after ``loc.reset()``; accuracy of the last estimate (the
truth: the contact point posed at the q of the last sample it fuses, where it poses its
answer), ``lost%`` against the fused truth
floor (the sum of the true point's best fits, any force per sample, over the samples the
estimate fuses; the particle filter, whose residual is the last sample's, against that
sample's floor), CPU time per update (each update timed; the hierarchical one also least
over ``--passes`` replays of the whole stream after ``reset()``), and the agreement of the
fused hierarchical answer with the fused brute force.

The hierarchical search is timed over ``--passes`` passes of the same trials (the other
trials run between two runs of one query, so its caches are as cold each time): ``best50`` /
``best99`` are the median / p99 over queries of each query's least CPU time, the search's own
latency, while ``lat``/``cpu`` are the first pass, interference included. The shared virtual
cores here stall a fixed compiled workload for tens of ms a few times in a thousand; the
``control`` line times 2 ms of such work after every query so that a run shows how much of
its tail is the machine's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numba import njit

from touchloc.bench.motion import STREAM_MOTION, STREAM_MOTION_DOC
from touchloc.localize.localizer import Localizer
from touchloc.localize.model import RobotModel
from touchloc.meshes import ROBOTS, load_robot
from touchloc.meshes.robot import resolve_urdf_ref

STRATS = ("hierarchical", "brute-force", "particle")
CONTROL_MS = 2.0  # CPU time of the fixed control workload timed after each query


@dataclass
class MeshBench:
    """Settings of one ``bench mesh`` run (the CLI's options, same names)."""

    robot: str = "panda"  #: a shipped robot, a name in BENCH_ROBOTS, a robot.yaml or a URDF
    #: "visual" | "collision" (None: the robot.yaml's ``bench.surface``, else "visual")
    surface: str | None = None
    noise: tuple[float, ...] = (0.01, 0.05, 0.2)  #: torque noise std levels, N·m
    trials: int = 500  #: contacts per noise level
    seed: int = 0
    strategies: tuple[str, ...] = STRATS
    brute_trials: int | None = None  #: brute force on only the first N trials per level
    scaling: int = 20  #: queries per size in the scaling table (0: skip it)
    scaling_sizes: tuple[int, ...] = (1000, 10000, 100000)  #: faces per link
    scaling_brute: int = 5  #: brute-force queries per size in the scaling table
    stream: int = 10  #: also after this many streamed samples per contact (0: skip)
    #: total joint motion (rad) of a streamed contact, drawn uniformly in [lo, hi]
    stream_motion: tuple[float, float] = STREAM_MOTION
    select: str | None = None  #: the localizer's link choice (None: its own)
    interleave: bool = False  #: time the strategies interleaved per trial
    passes: int = 3  #: timing passes of the hierarchical search over the same trials
    #: build the model with the robot.yaml's localizer options ``in_plane`` and ``edges``
    #: (the planar arm: in-plane faces only, edge fans), as the recovery envs do
    robot_options: bool = False
    plot: str | Path | None = "bench_mesh_cdf.png"  #: PNG of the error CDF (None: none)

    def __post_init__(self) -> None:
        if self.surface is None:
            self.surface = default_surface(self.robot)
        if self.surface not in ("visual", "collision"):
            raise ValueError(f"surface must be 'visual' or 'collision', got {self.surface!r}")
        bad = [s for s in self.strategies if s not in STRATS]
        if bad:
            raise ValueError(f"unknown strategies {bad}; choose from {list(STRATS)}")
        if int(self.trials) < 1 or int(self.passes) < 1 or not self.noise:
            raise ValueError("trials and passes must be at least 1, and noise non-empty")
        if self.robot_options and not _has_spec(self.robot):
            raise ValueError(f"robot_options needs a robot.yaml (a shipped robot or its path), "
                             f"got {self.robot!r}")
        if int(self.stream) < 0:
            raise ValueError(f"stream must be >= 0 samples, got {self.stream}")
        lo, hi = (float(x) for x in self.stream_motion)
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError(f"stream_motion must be 0 <= lo <= hi <= 1 rad, got "
                             f"{tuple(self.stream_motion)}")


#: robots the bench knows by name besides the shipped ones (touchloc.meshes.ROBOTS), as a
#: robot.yaml ``urdf`` reference
BENCH_ROBOTS: dict[str, str] = {
    "kuka": "pybullet_data:kuka_iiwa/model.urdf",
    "pybullet-panda": "pybullet_data:franka_panda/panda.urdf",
    "xarm6": "pybullet_data:xarm/xarm6_robot.urdf",
}


def _has_spec(name: str) -> bool:
    return name in ROBOTS or name.endswith((".yaml", ".yml"))


def robot_path(name: str) -> Path:
    """URDF of a shipped robot, of a robot.yaml (its path), of a name in
    :data:`BENCH_ROBOTS`, or ``name`` as the path of a URDF."""
    if _has_spec(name):
        return load_robot(name).urdf
    if name in BENCH_ROBOTS:
        return resolve_urdf_ref(BENCH_ROBOTS[name], Path.cwd())
    if Path(name).is_file():
        return Path(name)
    raise ValueError(f"unknown robot {name!r}: a name ({', '.join([*ROBOTS, *BENCH_ROBOTS])}), "
                     f"the path of a robot.yaml or of a URDF file")


def default_surface(name: str) -> str:
    """The surface the bench localizes on for ``name``: its robot.yaml's ``bench.surface``
    (shipped robots and robot.yaml paths), else 'visual'."""
    return load_robot(name).bench.surface if _has_spec(name) else "visual"


def limits(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    lo = np.where(np.isfinite(model.chain.lower), model.chain.lower, -np.pi)
    hi = np.where(np.isfinite(model.chain.upper), model.chain.upper, np.pi)
    return lo, hi


def sample_contacts(loc: Localizer, n: int, rng: np.random.Generator, mu: float = 0.5):
    """Random contacts: list of dicts (q, body index, global face, p_B, f_B, wrench). The
    faces are drawn in their body's own order, so that the contacts of a seed do not depend
    on the index's (tree) order."""
    ix = loc.index
    lo, hi = limits(loc.model)
    out = []
    for _ in range(n):
        bi = int(rng.integers(len(ix.bodies)))
        faces = np.flatnonzero(ix.face_body == bi)
        faces = faces[np.argsort(ix.face_id[faces], kind="stable")]
        w = ix.area[faces] / ix.area[faces].sum()
        g = int(faces[min(np.searchsorted(np.cumsum(w), rng.random()), len(faces) - 1)])
        u, v = rng.random(2)
        if u + v > 1:
            u, v = 1 - u, 1 - v
        T = ix.tri[g]
        p_B = T[0] + u * (T[1] - T[0]) + v * (T[2] - T[0])
        nrm = ix.nrm[g]
        a = np.where(abs(nrm[0]) < 0.9, [1.0, 0, 0], [0, 1.0, 0])
        t1 = np.cross(nrm, a)
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(nrm, t1)
        ang, rad = rng.uniform(0, 2 * np.pi), mu * np.sqrt(rng.random())
        f_B = -nrm + rad * (np.cos(ang) * t1 + np.sin(ang) * t2)
        f_B *= rng.uniform(10, 30) / np.linalg.norm(f_B)
        q = rng.uniform(lo, hi)
        out.append(dict(q=q, bi=bi, g=g, p_B=p_B, f_B=f_B))
    return out


def truth_tau(model: RobotModel, c: dict, body_index: int) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free τ (n,) of contact ``c`` and its world point (3,)."""
    X_WB, A = model.body_poses(c["q"])
    w = np.concatenate([c["f_B"], np.cross(c["p_B"], c["f_B"])])
    p_W = X_WB[body_index, :3, :3] @ c["p_B"] + X_WB[body_index, :3, 3]
    return A[body_index] @ w, p_W


def truth_floor(model: RobotModel, c: dict, body_index: int, tau: np.ndarray,
                sigma: float) -> float:
    """Whitened residual of the best fit of ``tau`` (n,) N·m at the true contact point with
    any force (no cone): a lower bound on what the truth's own hypothesis can fit. A wrong-link
    answer below it is a miss that no ranking by residual can avoid."""
    _, A = model.body_poses(c["q"])
    p = c["p_B"]
    S = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
    M = (A[body_index][:, :3] + A[body_index][:, 3:] @ S) / sigma  # τ of a force at p
    f, *_ = np.linalg.lstsq(M, tau / sigma, rcond=None)
    return float(np.sum((tau / sigma - M @ f) ** 2))


def _uncertified_miss(r: dict) -> bool:
    # a wrong link that no ranking excuses, answered by a refinement that could not certify
    # its best single-point fit over every face (a face past the refined top may fit better)
    return not r["ok"] and not r["beyond"] and r.get("certified", float("nan")) == 0.0


def _pct(x) -> float:
    return float(100.0 * np.mean(x)) if len(x) else float("nan")


def subdivide_model(model: RobotModel, target: int) -> RobotModel:
    """The model with each body's triangles midpoint-subdivided to about ``target`` faces."""
    bodies = []
    for b in model.bodies:
        T, N, A, L = b.triangles, b.normals, b.areas, b.face_link
        while len(T) * 4 <= target * 2:
            a, b_, c = T[:, 0], T[:, 1], T[:, 2]
            m01, m12, m20 = (a + b_) / 2, (b_ + c) / 2, (c + a) / 2
            T = np.concatenate([np.stack([a, m01, m20], 1), np.stack([m01, b_, m12], 1),
                                np.stack([m20, m12, c], 1), np.stack([m01, m12, m20], 1)])
            N, A, L = np.tile(N, (4, 1)), np.tile(A / 4, 4), np.tile(L, 4)
        bodies.append(replace(b, triangles=np.ascontiguousarray(T), normals=N, areas=A,
                              face_link=L))
    return replace(model, bodies=bodies)


def run(cfg: MeshBench) -> dict:
    """Run the bench; returns its results as JSON data (see :func:`summarize` and
    :func:`scaling` for the keys; ``"model"`` describes the robot and its preparation)."""
    from tqdm import tqdm

    path = robot_path(cfg.robot)
    opts = {}
    if cfg.robot_options:
        spec = load_robot(cfg.robot).localizer
        opts = dict(in_plane=spec.in_plane, edges=spec.edges)
    model = RobotModel.from_urdf(path, surface=cfg.surface, **opts)
    t0 = time.perf_counter()
    locs = {}
    kw = {"select": cfg.select} if cfg.select else {}
    for s in cfg.strategies:
        locs[s] = Localizer(model, friction=0.5, noise_std=cfg.noise[0], strategy=s, **kw)
    ref = next(iter(locs.values()))
    info = {"urdf": str(path), "faces": int(model.n_faces), "joints": int(model.n_joints),
            "options": opts,
            "preparation_s": time.perf_counter() - t0,
            "dropped_buried": ref.index.dropped_buried}
    rows = []
    n_ctl = control_iterations(CONTROL_MS)
    lengths = link_lengths(model)
    for sigma in cfg.noise:
        rng = np.random.default_rng([cfg.seed, int(round(sigma * 1e6))])
        for s in cfg.strategies:
            locs[s] = Localizer(model, friction=0.5, noise_std=sigma, strategy=s, **kw)
            if s == "particle":
                locs[s].particle_filter.rng = np.random.default_rng(cfg.seed)
        contacts = sample_contacts(ref, cfg.trials, rng)
        # the trials: truth and noisy τ (the same random stream whatever the order of timing)
        trials = []
        for c in contacts:
            k = int(ref.index.bodies[c["bi"]])
            tau0, p_W = truth_tau(model, c, k)
            tau = tau0 + rng.normal(scale=sigma, size=model.n_joints)
            trials.append((c, tau0, tau, p_W, str(ref._link_names[c["g"]]), model.bodies[k].name,
                           int(ref.index.face_id[c["g"]]), truth_floor(model, c, k, tau, sigma)))
        # each strategy in a pass of its own (a robot runs one: brute force's sweeps over
        # every face would leave the hierarchical search cold caches), unless --interleave
        passes = [list(locs)] if cfg.interleave else [[s] for s in locs]
        for names in passes:
            for s in names:  # compile and warm up outside the timed loop
                c = contacts[0]
                locs[s].localize(c["q"], truth_tau(model, c, int(ref.index.bodies[c["bi"]]))[0],
                                 force=True)
            for i, (c, _, tau, p_W, link, body, face, floor) in enumerate(
                    tqdm(trials, desc=f"sigma={sigma} {'/'.join(names)}", leave=False,
                         disable=None)):
                for s in names:
                    loc = locs[s]
                    if s == "brute-force" and cfg.brute_trials is not None \
                            and i >= cfg.brute_trials:
                        continue
                    t, tc = time.perf_counter(), time.process_time()
                    est = loc.localize(c["q"], tau, force=True)
                    dt = 1e3 * (time.perf_counter() - t)
                    dc = 1e3 * (time.process_time() - tc)
                    opt = est.optimum or est.best
                    rows.append(dict(
                        sigma=sigma, trial=i, strategy=s, link=link, ok=est.best.link == link,
                        ok_opt=opt.link == link,
                        beyond=est.best.link != link and est.best.residual < floor,
                        err=(err := 1e3 * float(np.linalg.norm(est.best.point_world - p_W))),
                        in5=err <= 50.0 * lengths[link],
                        cov=est.region.contains_face(body, face), size=est.region.count,
                        poss=est.region.possible, ms=dt, cpu=dc,
                        solves=est.stats["nnls_solves"], r2=opt.residual,
                        r2_best=est.best.residual,
                        certified=est.stats.get("refine_certified", float("nan")),
                        ms_min=dt, cpu_min=dc, control=float("nan")))
                    if s == "hierarchical" and cfg.passes > 1:
                        # the same fixed work after every query, in the same conditions
                        tc = time.process_time()
                        _control_work(n_ctl)
                        rows[-1]["control"] = 1e3 * (time.process_time() - tc)
            if names == ["hierarchical"] and cfg.passes > 1:
                retime(locs["hierarchical"], trials, [r for r in rows if r["sigma"] == sigma
                                                      and r["strategy"] == "hierarchical"],
                       cfg.passes - 1, f"sigma={sigma} timing passes")
        if cfg.stream > 0:
            rows += stream_rows(cfg, locs, trials, sigma, lengths)
    res = summarize(cfg, rows, ref)
    res["model"] = info
    if cfg.plot is not None:
        plot(cfg, rows, list(res["links_order"]), res["main_sigma"], cfg.plot)
    if cfg.scaling > 0:
        res["scaling"] = scaling(cfg, model if cfg.surface == "collision" else
                                 RobotModel.from_urdf(path, surface="collision"))
    return res


def stream_rows(cfg: MeshBench, locs: dict[str, Localizer], trials: list, sigma: float,
                lengths: dict[str, float]) -> list[dict]:
    """The streamed rows of one noise level: each trial's stream (:func:`stream_contact`,
    seeded by (seed, sigma, trial)) fed to every strategy in a pass of its own (brute force
    on ``cfg.brute_trials`` only), the hierarchical one retimed over ``cfg.passes``."""
    from tqdm import tqdm

    ref = next(iter(locs.values()))
    model = ref.model
    streams = []
    for i, (c, *_) in enumerate(trials):
        rng = np.random.default_rng([cfg.seed, int(round(sigma * 1e6)), i, 1])
        streams.append(stream_contact(model, c, int(ref.index.bodies[c["bi"]]), cfg.stream,
                                      sigma, rng, cfg.stream_motion))
    out = []
    for s, loc in locs.items():
        n = len(trials)
        if s == "brute-force" and cfg.brute_trials is not None:
            n = min(n, cfg.brute_trials)
        if n == 0:
            continue
        play_stream(loc, streams[0])  # compile and warm up the fusion outside the timed loop
        rows = []
        for i in tqdm(range(n), desc=f"sigma={sigma} {s}-stream{cfg.stream}", leave=False,
                      disable=None):
            c, _, _, _, link, body, face, _ = trials[i]
            rows.append(stream_row(loc, s, streams[i], c, int(ref.index.bodies[c["bi"]]),
                                   sigma, i, link, body, face, lengths[link]))
        if s == "hierarchical" and cfg.passes > 1:
            retime_streams(loc, streams[:n], rows, cfg.passes - 1,
                           f"sigma={sigma} stream timing passes")
        out += rows
    return out


@njit(cache=True)
def _control_work(n: int) -> float:
    # a fixed compiled workload: its spread over repeats is the machine's, not the search's
    s = 0.0
    for i in range(n):
        s += np.sqrt(i + 1e-9 * s)
    return s


def control_iterations(cpu_ms: float) -> int:
    """Iterations (int) of the control workload that take about ``cpu_ms`` of CPU time."""
    _control_work(10)
    n = 200_000
    t = time.process_time()
    _control_work(n)
    per = max(time.process_time() - t, 1e-6) / n
    return max(int(1e-3 * cpu_ms / per), 1)


def retime(loc: Localizer, trials: list, rows: list[dict], passes: int, desc: str) -> None:
    """Time ``passes`` more passes of ``loc.localize`` over ``trials``, keeping each query's
    least wall and CPU time in ``rows`` (``ms_min``, ``cpu_min``). Between two runs of one
    query the other trials run, so the caches are as cold as in the first pass; the answers
    must not change."""
    from tqdm import tqdm

    for _ in tqdm(range(passes), desc=desc, leave=False, disable=None):
        for (c, _, tau, *_), r in zip(trials, rows):
            t, tc = time.perf_counter(), time.process_time()
            est = loc.localize(c["q"], tau, force=True)
            dt = 1e3 * (time.perf_counter() - t)
            dc = 1e3 * (time.process_time() - tc)
            if est.best.residual != r["r2_best"]:
                raise RuntimeError("the same query gave another answer on a timing pass")
            r["ms_min"] = min(r["ms_min"], dt)
            r["cpu_min"] = min(r["cpu_min"], dc)


def link_lengths(model: RobotModel) -> dict[str, float]:
    """Length (m) of each link with a surface: the extent of its mesh's vertices (each once)
    along their principal axis (the direction they spread most: along the arm for an
    elongated link; the planar arm's links: 1.0)."""
    out = {}
    for b in model.bodies:
        for j, lk in enumerate(b.links):
            V = np.unique(b.triangles[b.face_link == j].reshape(-1, 3), axis=0)
            if not len(V):
                continue
            C = V - V.mean(axis=0)
            x = C @ np.linalg.svd(C, full_matrices=False)[2][0]
            out[lk] = float(x.max() - x.min())
    return out


def stream_contact(model: RobotModel, c: dict, body_index: int, k: int, sigma: float,
                   rng: np.random.Generator,
                   motion: tuple[float, float] = STREAM_MOTION) -> dict:
    """``k`` samples of contact ``c`` (:func:`sample_contacts`) persisting while the arm
    moves (:data:`touchloc.bench.motion.STREAM_MOTION_DOC`); τ by :func:`truth_tau`, as the
    single-shot trials.

    Returns q (k, n) rad, tau (k, n) N·m (noise ``sigma``), tau0 (k, n) noise-free, p_W
    (k, 3) m the contact point posed at each q, scale (k,) the force's factor, and motion
    the max-abs joint change from the first sample to the last (rad)."""
    lo, hi = limits(model)
    n = model.n_joints
    q0 = np.asarray(c["q"], dtype=float)
    d = rng.normal(size=n)
    d /= np.abs(d).max()
    total = rng.uniform(*motion)
    d = np.where((q0 + total * d > hi) | (q0 + total * d < lo), -d, d)
    amp, phi = rng.uniform(0.0, 0.5), rng.uniform(0.0, 2 * np.pi)
    s = np.arange(k) / max(k - 1, 1)
    Q = np.clip(q0 + total * s[:, None] * d, lo, hi)
    scale = 1.0 + amp * np.sin(phi + np.pi * s)
    tau0, p_W = np.zeros((k, n)), np.zeros((k, 3))
    for i in range(k):
        tau0[i], p_W[i] = truth_tau(model, dict(c, q=Q[i], f_B=scale[i] * c["f_B"]),
                                    body_index)
    tau = tau0 + rng.normal(scale=sigma, size=(k, n))
    return dict(q=Q, tau=tau, tau0=tau0, p_W=p_W, scale=scale,
                motion=float(np.abs(Q[-1] - Q[0]).max()))


def play_stream(loc: Localizer, st: dict) -> tuple:
    """Feed stream ``st`` (:func:`stream_contact`) through ``loc.update(..., force=True)``
    after ``loc.reset()`` (and reset after). Returns the last estimate, per update wall and
    CPU ms (k,), NNLS solves (k,) and samples fused (k,), the samples the last one fuses
    (indices into the stream: the fusion's rule replayed, checked against ``est.n_samples``,
    else its last ``n_samples``) and the number of restarts."""
    Q, T = st["q"], st["tau"]
    k = len(Q)
    ms, cpu, sol, ns = np.zeros(k), np.zeros(k), np.zeros(k), np.zeros(k, dtype=np.int64)
    move = float(getattr(loc, "fusion_move", 0.005))
    window = int(getattr(loc, "fusion_window", 10))
    # the fusion's window: the samples kept (one within fusion_move of the last kept
    # configuration is not; a restart keeps only its own)
    held: list[int] = []
    restarts = 0
    loc.reset()
    for i in range(k):
        t, tc = time.perf_counter(), time.process_time()
        est = loc.update(Q[i], T[i], force=True)
        ms[i] = 1e3 * (time.perf_counter() - t)
        cpu[i] = 1e3 * (time.process_time() - tc)
        sol[i] = est.stats.get("nnls_solves", float("nan"))
        ns[i] = getattr(est, "n_samples", 1)
        if not (held and np.abs(Q[i] - Q[held[-1]]).max() < move):
            held = [*held, i][-window:]
        if est.stats.get("restarted", 0.0):
            restarts += 1
            held = [i]
    loc.reset()
    n_s = int(getattr(est, "n_samples", 1))
    kept = held if len(held) == n_s else list(range(k - n_s, k))
    return est, ms, cpu, sol, ns, kept, restarts


def stream_row(loc: Localizer, strategy: str, st: dict, c: dict, body_index: int,
               sigma: float, trial: int, link: str, body: str, face: int,
               length: float) -> dict:
    """One streamed trial of ``strategy``: ``st`` (:func:`stream_contact`) fed through
    ``loc.update``; the last estimate's accuracy against the contact point at the last
    sample it fuses, its lost-beyond-ranking test against the fused truth floor (the particle
    filter's residual is the last sample's: against that sample's floor), and the cost
    per update."""
    est, ms, cpu, sol, ns, kept, restarts = play_stream(loc, st)
    model = loc.model
    if strategy == "particle":
        kept = [len(st["q"]) - 1]
    floor = sum(truth_floor(model, dict(c, q=st["q"][i]), body_index, st["tau"][i], sigma)
                for i in kept)
    opt = est.optimum or est.best
    # the estimate's world point is posed at the last sample it fused
    err = 1e3 * float(np.linalg.norm(est.best.point_world - st["p_W"][kept[-1]]))
    return dict(sigma=sigma, trial=trial, strategy=f"{strategy}-stream{len(st['q'])}",
                link=link, ok=est.best.link == link, ok_opt=opt.link == link,
                beyond=est.best.link != link and est.best.residual < floor, err=err,
                in5=err <= 50.0 * length, cov=est.region.contains_face(body, face),
                size=est.region.count, poss=est.region.possible, ms=float(ms.mean()),
                cpu=float(cpu.mean()), solves=float(np.nanmean(sol)), r2=opt.residual,
                r2_best=est.best.residual, best_face=(est.best.body, int(est.best.face)),
                certified=est.stats.get("refine_certified", float("nan")),
                ms_min=float(ms.mean()), cpu_min=float(cpu.mean()), control=float("nan"),
                upd_ms=ms, upd_cpu=cpu, upd_cpu_min=cpu.copy(), upd_solves=sol,
                upd_ns=ns,
                n_samples=int(getattr(est, "n_samples", 1)), restarts=restarts,
                motion=st["motion"])


def retime_streams(loc: Localizer, streams: list[dict], rows: list[dict], passes: int,
                   desc: str) -> None:
    """``passes`` more replays of each stream (after ``reset()``, the other trials' streams
    between two replays of one), keeping each update's least CPU time in ``rows``
    (``upd_cpu_min``, and ``cpu_min`` their mean); the answers must not change."""
    from tqdm import tqdm

    for _ in tqdm(range(passes), desc=desc, leave=False, disable=None):
        for st, r in zip(streams, rows):
            est, _, cpu, *_ = play_stream(loc, st)
            if est.best.residual != r["r2_best"]:
                raise RuntimeError("the same stream gave another answer on a timing pass")
            r["upd_cpu_min"] = np.minimum(r["upd_cpu_min"], cpu)
            r["cpu_min"] = float(r["upd_cpu_min"].mean())


def _timing(R: list[dict]) -> dict:
    # streamed rows: over every update of every trial (``updates`` of them)
    per_update = "upd_cpu" in R[0]
    k_ms, k_cpu, k_sol, k_best = (("upd_ms", "upd_cpu", "upd_solves", "upd_cpu_min")
                                  if per_update else ("ms", "cpu", "solves", "cpu_min"))
    ms, cpu, sol, best = (np.hstack([r[k] for r in R]) for k in (k_ms, k_cpu, k_sol, k_best))
    extra = {}
    if per_update:
        ns = np.hstack([r["upd_ns"] for r in R])
        full = best[ns == ns.max()]
        # the updates that fused the most samples (the window full, on long enough streams)
        extra = dict(updates=int(len(cpu)), most_samples=int(ns.max()),
                     most_samples_updates=int(len(full)),
                     most_samples_cpu_ms_best_median=float(np.median(full)),
                     most_samples_cpu_ms_best_p99=float(np.percentile(full, 99)))
    return extra | dict(latency_ms_median=float(np.median(ms)),
                latency_ms_p99=float(np.percentile(ms, 99)),
                cpu_ms_median=float(np.median(cpu)), cpu_ms_p99=float(np.percentile(cpu, 99)),
                cpu_ms_best_median=float(np.median(best)),
                cpu_ms_best_p99=float(np.percentile(best, 99)),
                solves_median=float(np.median(sol)), solves_p99=float(np.percentile(sol, 99)),
                n=len(R))


def summarize(cfg: MeshBench, rows: list[dict], ref: Localizer) -> dict:
    """The bench's results from its per-query rows, as JSON data.

    ``by_noise[sigma][strategy][link]``: accuracy per true link (and ``"all"``);
    ``links``: those of the first strategy at the main noise level (0.05 if run, else the
    first); ``strategies[strategy]``: latency, CPU time, NNLS solves (``by_noise`` per level,
    ``control_*`` the fixed workload timed after each hierarchical query); with both
    hierarchical and brute force, their agreement and time ratios.
    """
    res: dict = {"robot": cfg.robot, "seed": cfg.seed, "trials": cfg.trials,
                 "noise": list(cfg.noise), "passes": cfg.passes, "strategies": {}, "links": {},
                 "by_noise": {}}
    links = [str(x) for x in dict.fromkeys(ref._link_names)]
    main_sigma = 0.05 if 0.05 in cfg.noise else cfg.noise[0]
    res["links_order"], res["main_sigma"] = links, main_sigma
    strats = list(dict.fromkeys(r["strategy"] for r in rows))
    for sigma in cfg.noise:
        by = res["by_noise"].setdefault(str(sigma), {})
        for s in strats:
            for lk in links:
                R = [r for r in rows if r["sigma"] == sigma and r["strategy"] == s
                     and r["link"] == lk]
                if not R:
                    continue
                e = np.array([r["err"] for r in R])
                d = dict(n=len(R), correct_link_pct=_pct([r["ok"] for r in R]),
                         optimum_link_pct=_pct([r["ok_opt"] for r in R]),
                         beyond_ranking_pct=_pct([r["beyond"] for r in R]),
                         uncertified_miss_pct=_pct([_uncertified_miss(r) for r in R]),
                         err_mm_median=float(np.median(e)),
                         err_mm_p90=float(np.percentile(e, 90)),
                         within5_pct=_pct([r["in5"] for r in R]),
                         coverage_pct=_pct([r["cov"] for r in R]),
                         region_median=float(np.median([r["size"] for r in R])),
                         possible_median=float(np.median([r["poss"] for r in R])))
                if "n_samples" in R[0]:
                    d |= _stream_stats(R)
                by.setdefault(s, {})[lk] = d
                if s == cfg.strategies[0] and sigma == main_sigma:
                    res["links"][lk] = d
            R = [r for r in rows if r["sigma"] == sigma and r["strategy"] == s]
            if R:
                by.setdefault(s, {})["all"] = dict(
                    n=len(R), correct_link_pct=_pct([r["ok"] for r in R]),
                    optimum_link_pct=_pct([r["ok_opt"] for r in R]),
                    beyond_ranking_pct=_pct([r["beyond"] for r in R]),
                    within5_pct=_pct([r["in5"] for r in R]),
                    coverage_pct=_pct([r["cov"] for r in R]))
                if "n_samples" in R[0]:
                    by[s]["all"] |= _stream_stats(R)
    for s in strats:
        R = [r for r in rows if r["strategy"] == s]
        d = _timing(R)
        res["strategies"][s] = d
        if len(cfg.noise) > 1:
            d["by_noise"] = {str(sigma): _timing(S) for sigma in cfg.noise
                             if (S := [r for r in R if r["sigma"] == sigma])}
        ctl = np.array([r["control"] for r in R if r["control"] == r["control"]])
        if len(ctl):
            # the same fixed work every time: its tail is the machine's interference
            d["control_cpu_ms_median"] = float(np.median(ctl))
            d["control_cpu_ms_p99"] = float(np.percentile(ctl, 99))
            d["control_over_10ms"] = int((ctl > 10.0).sum())
            d["control_n"] = len(ctl)
            first = np.array([r["cpu"] for r in R if r["control"] == r["control"]])
            d["over_10ms"] = int((first > 10.0).sum())
    if "hierarchical" in cfg.strategies and "brute-force" in cfg.strategies:
        H = {(r["sigma"], r["trial"]): r for r in rows if r["strategy"] == "hierarchical"}
        B = [r for r in rows if r["strategy"] == "brute-force"]
        agree = [abs(H[(b["sigma"], b["trial"])]["r2"] - b["r2"]) <= 1e-9 * max(1.0, b["r2"])
                 for b in B]
        res["agreement_pct"] = _pct(agree)
        res["agreement_n"] = len(B)
        # the answer (best, after the single-point refinement): the same in both searches
        same = [abs(H[(b["sigma"], b["trial"])]["r2_best"] - b["r2_best"])
                <= 1e-9 * max(1.0, b["r2_best"]) for b in B]
        res["answer_agreement_pct"] = _pct(same)
        st = res["strategies"]
        res["speedup_median"] = (st["brute-force"]["latency_ms_median"]
                                 / st["hierarchical"]["latency_ms_median"])
        res["cpu_speedup_median"] = (st["brute-force"]["cpu_ms_median"]
                                     / st["hierarchical"]["cpu_ms_median"])
        res["solve_ratio_median"] = (st["brute-force"]["solves_median"]
                                     / st["hierarchical"]["solves_median"])
        cert = [r["certified"] for r in rows if r["strategy"] == "hierarchical"
                and r["certified"] == r["certified"]]
        if cert:
            res["refine_certified_pct"] = _pct(cert)
            res["refine_certified_n"] = len(cert)
        if cfg.stream > 0:
            hs, bs = f"hierarchical-stream{cfg.stream}", f"brute-force-stream{cfg.stream}"
            H = {(r["sigma"], r["trial"]): r for r in rows if r["strategy"] == hs}
            B = [r for r in rows if r["strategy"] == bs]
            if B:
                # the fused optimum (what the search certifies), and the fused answer: the
                # same face, or a tie of equal residual
                res["stream_agreement_pct"] = _pct([
                    abs(H[(b["sigma"], b["trial"])]["r2"] - b["r2"]) <= 1e-9 * max(1.0, b["r2"])
                    for b in B])
                res["stream_answer_agreement_pct"] = _pct([
                    (h := H[(b["sigma"], b["trial"])])["best_face"] == b["best_face"]
                    or abs(h["r2_best"] - b["r2_best"]) <= 1e-9 * max(1.0, b["r2_best"])
                    for b in B])
                res["stream_agreement_n"] = len(B)
                # (sigma, trial) of the fused optima that differ, to replay them
                res["stream_disagreements"] = [
                    [b["sigma"], b["trial"]] for b in B
                    if abs(H[(b["sigma"], b["trial"])]["r2"] - b["r2"]) > 1e-9 * max(1.0, b["r2"])]
    if cfg.stream > 0:
        res["stream"] = {"samples": cfg.stream, "motion_rad": list(cfg.stream_motion),
                         "motion_model": STREAM_MOTION_DOC}
    return res


def _stream_stats(R: list[dict]) -> dict:
    return dict(n_samples_median=float(np.median([r["n_samples"] for r in R])),
                restarted_pct=_pct([r["restarts"] > 0 for r in R]),
                motion_rad_median=float(np.median([r["motion"] for r in R])))


def plot(cfg: MeshBench, rows: list[dict], links: list[str], sigma: float,
         path: str | Path) -> None:
    """PNG of the position error's CDF per true link (first strategy, noise ``sigma``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = cfg.strategies[0]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for lk in links:
        e = np.sort([r["err"] for r in rows if r["strategy"] == s and r["sigma"] == sigma
                     and r["link"] == lk])
        if len(e):
            ax.plot(e, np.arange(1, len(e) + 1) / len(e), label=lk)
    ax.set_xscale("log")
    ax.set_xlabel("position error (mm)")
    ax.set_ylabel("fraction of trials")
    ax.set_title(f"{cfg.robot}: {s}, sigma = {sigma} N·m")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def scaling(cfg: MeshBench, base: RobotModel) -> list[dict]:
    """Latency over ``base`` remeshed to each of ``cfg.scaling_sizes`` faces per link
    (hygiene off, sigma 0.05): one dict per size and strategy."""
    from tqdm import tqdm

    out = []
    for target in tqdm(cfg.scaling_sizes, desc="scaling", leave=False, disable=None):
        m = subdivide_model(base, target)
        per_link = int(np.median([b.n_faces for b in m.bodies]))
        rng = np.random.default_rng([cfg.seed, target])
        locs, prep = {}, {}
        for s in cfg.strategies:
            if s == "particle":
                continue  # a baseline of its own; its cost does not scale with faces
            t0 = time.perf_counter()
            locs[s] = Localizer(m, noise_std=0.05, strategy=s, hygiene=False)
            prep[s] = time.perf_counter() - t0
        ref = next(iter(locs.values()))
        cs = sample_contacts(ref, cfg.scaling, rng)
        for loc in locs.values():
            c = cs[0]
            loc.localize(c["q"], truth_tau(m, c, int(ref.index.bodies[c["bi"]]))[0], force=True)
        taus = [truth_tau(m, c, int(ref.index.bodies[c["bi"]]))[0]
                + rng.normal(scale=0.05, size=m.n_joints) for c in cs]
        for s, loc in locs.items():
            ms, cpu, sol = [], [], []
            n_q = cfg.scaling_brute if s == "brute-force" else len(cs)
            for c, tau in list(zip(cs, taus))[:n_q]:
                t, tc = time.perf_counter(), time.process_time()
                est = loc.localize(c["q"], tau, force=True)
                ms.append(1e3 * (time.perf_counter() - t))
                cpu.append(1e3 * (time.process_time() - tc))
                sol.append(est.stats["nnls_solves"])
            d = dict(faces=per_link, strategy=s, latency_ms_median=float(np.median(ms)),
                     cpu_ms_median=float(np.median(cpu)),
                     solves_median=float(np.median(sol)), queries=len(ms),
                     preparation_s=prep[s])
            out.append(d)
    return out
