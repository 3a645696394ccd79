"""``touchloc bench mesh``: contact localization on mesh arms, per strategy.

Random single contacts (a body chosen uniformly, a face by area among its searchable faces, a
uniform point on it, a force of 10–30 N uniform inside the friction cone, μ = 0.5, q uniform
within the joint limits), τ = Jᵀf from the model plus Gaussian noise. Prints, per true link,
correct-link % of the answer (``est.best``, per the localizer's ``select``) and of the
minimum-residual face (``est.optimum``), the share of trials lost beyond any ranking by
residual (``lost%``: the answer is on a wrong link and fits τ better than the true point can,
with any force), position error median/p90 (mm), region coverage
(true face inside ``est.region``, cells and unresolved clusters included) and size (faces
certified under the threshold, faces possibly under); per strategy latency median/p99, NNLS
solves and the agreement of hierarchical with brute force (optimum residuals of the relaxed
fit, and the answers after the single-point refinement); and a scaling
table over the same links remeshed (midpoint subdivision of the collision meshes) to
~1k/10k/100k faces. Each strategy is timed in a pass of its own over the same trials
(``--interleave``: all strategies per trial, so that each query runs after the others' cache
traffic; the answers are the same either way). The particle filter is reported single-shot
(``particle``) and after
``--stream`` samples of the same contact fed through ``loc.update`` (``particle-stream10``:
accuracy of the last estimate, latency per sample).

The hierarchical search is timed over ``--passes`` passes of the same trials (the other
trials run between two runs of one query, so its caches are as cold each time): ``best50`` /
``best99`` are the median / p99 over queries of each query's least CPU time, the search's own
latency, while ``lat``/``cpu`` are the first pass, interference included. The shared virtual
cores here stall a fixed compiled workload for tens of ms a few times in a thousand; the
``control`` line times 2 ms of such work after every query so that a run shows how much of
its tail is the machine's.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from numba import njit

from touchloc.localize.localizer import Localizer
from touchloc.localize.model import RobotModel
from touchloc.meshes import ROBOTS, load_robot
from touchloc.meshes.robot import resolve_urdf_ref

STRATS = ("hierarchical", "brute-force", "particle")
CONTROL_MS = 2.0  # CPU time of the fixed control workload timed after each query


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="panda",
                        help="a shipped robot (panda, curved, planar) | kuka | path to a "
                             "robot.yaml or a URDF (default panda)")
    parser.add_argument("--surface", default=None, choices=("visual", "collision"),
                        help="meshes to localize on (default: the robot.yaml's "
                             "bench.surface, visual)")
    parser.add_argument("--noise", type=float, nargs="+", default=[0.01, 0.05, 0.2],
                        help="torque noise std levels, N·m")
    parser.add_argument("--trials", type=int, default=500, help="contacts per noise level")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--strategies", nargs="+", default=list(STRATS), choices=STRATS)
    parser.add_argument("--brute-trials", type=int, default=None,
                        help="brute force on only the first N trials per noise level")
    parser.add_argument("--scaling", type=int, default=20,
                        help="queries per size in the scaling table (0: skip it)")
    parser.add_argument("--scaling-sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    parser.add_argument("--scaling-brute", type=int, default=5,
                        help="brute-force queries per size in the scaling table (it is slow)")
    parser.add_argument("--stream", type=int, default=10,
                        help="particle filter: also report it after this many streamed "
                             "samples of each contact (loc.update; 0: skip)")
    parser.add_argument("--select", default=None, choices=("evidence", "residual"),
                        help="localizer link choice (default: its own)")
    parser.add_argument("--interleave", action="store_true",
                        help="time the strategies interleaved per trial (as before: each "
                             "query then runs after the others' cache traffic) instead of "
                             "one pass per strategy over the same trials")
    parser.add_argument("--passes", type=int, default=3,
                        help="timing passes of the hierarchical search over the same trials: "
                             "each query's latency is also reported as its least over the "
                             "passes (the machine's interference removed, caches as cold as "
                             "in the first pass); a fixed compiled workload timed beside "
                             "every query shows that interference (1: first pass only)")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--plot", type=Path, default=Path("bench_mesh_cdf.png"))


#: robots the bench knows by name besides the shipped ones: pybullet_data's KUKA iiwa
ALIASES = {"kuka": "pybullet_data:kuka_iiwa/model.urdf"}


def robot_path(name: str) -> Path:
    """URDF of a shipped robot, of a robot.yaml (path), of an alias, or a URDF path."""
    if name in ROBOTS or name.endswith((".yaml", ".yml")):
        return load_robot(name).urdf
    if name in ALIASES:
        return resolve_urdf_ref(ALIASES[name], Path.cwd())
    return Path(name)


def default_surface(name: str) -> str:
    """The surface the bench localizes on for ``name``: its robot.yaml's ``bench.surface``
    (shipped robots and robot.yaml paths), else 'visual'."""
    if name in ROBOTS or name.endswith((".yaml", ".yml")):
        return load_robot(name).bench.surface
    return "visual"


def limits(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    lo = np.where(np.isfinite(model.chain.lower), model.chain.lower, -np.pi)
    hi = np.where(np.isfinite(model.chain.upper), model.chain.upper, np.pi)
    return lo, hi


def sample_contacts(loc: Localizer, n: int, rng: np.random.Generator, mu: float = 0.5):
    """Random contacts: list of dicts (q, body index, global face, p_B, f_B, wrench)."""
    ix = loc.index
    lo, hi = limits(loc.model)
    out = []
    for _ in range(n):
        bi = int(rng.integers(len(ix.bodies)))
        faces = np.flatnonzero(ix.face_body == bi)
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


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    path = robot_path(args.robot)
    if args.surface is None:
        args.surface = default_surface(args.robot)
    print(f"touchloc bench mesh: robot {args.robot} ({path}), surface {args.surface}, "
          f"seed {args.seed}, trials {args.trials}, noise {args.noise}")
    model = RobotModel.from_urdf(path, surface=args.surface)
    t0 = time.perf_counter()
    locs = {}
    kw = {"select": args.select} if args.select else {}
    for s in args.strategies:
        locs[s] = Localizer(model, friction=0.5, noise_std=args.noise[0], strategy=s, **kw)
    print(f"  {model.n_faces} faces, {model.n_joints} joints; preparation (trees/hygiene, "
          f"cached on disk) {time.perf_counter() - t0:.1f} s; dropped buried faces: "
          f"{next(iter(locs.values())).index.dropped_buried}")
    ref = next(iter(locs.values()))
    rows = []
    n_ctl = control_iterations(CONTROL_MS)
    for sigma in args.noise:
        rng = np.random.default_rng([args.seed, int(round(sigma * 1e6))])
        for s in args.strategies:
            locs[s] = Localizer(model, friction=0.5, noise_std=sigma, strategy=s, **kw)
            if s == "particle":
                locs[s].particle_filter.rng = np.random.default_rng(args.seed)
        contacts = sample_contacts(ref, args.trials, rng)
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
        passes = [list(locs)] if args.interleave else [[s] for s in locs]
        for names in passes:
            for s in names:  # compile and warm up outside the timed loop
                c = contacts[0]
                locs[s].localize(c["q"], truth_tau(model, c, int(ref.index.bodies[c["bi"]]))[0],
                                 force=True)
            for i, (c, tau0, tau, p_W, link, body, face, floor) in enumerate(
                    tqdm(trials, desc=f"sigma={sigma} {'/'.join(names)}", leave=False,
                         disable=None)):
                for s in names:
                    loc = locs[s]
                    if s == "brute-force" and args.brute_trials is not None \
                            and i >= args.brute_trials:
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
                        err=1e3 * float(np.linalg.norm(est.best.point_world - p_W)),
                        cov=est.region.contains_face(body, face), size=est.region.count,
                        poss=est.region.possible, ms=dt, cpu=dc,
                        solves=est.stats["nnls_solves"], r2=opt.residual,
                        r2_best=est.best.residual,
                        certified=est.stats.get("refine_certified", float("nan")),
                        ms_min=dt, cpu_min=dc, control=float("nan")))
                    if s == "hierarchical" and args.passes > 1:
                        # the same fixed work after every query, in the same conditions
                        tc = time.process_time()
                        _control_work(n_ctl)
                        rows[-1]["control"] = 1e3 * (time.process_time() - tc)
                    if s == "particle" and args.stream > 0:
                        rows.append(stream_row(loc, c, tau0, p_W, sigma, i, link, body, face,
                                               args))
            if names == ["hierarchical"] and args.passes > 1:
                retime(locs["hierarchical"], trials, [r for r in rows if r["sigma"] == sigma
                                                      and r["strategy"] == "hierarchical"],
                       args.passes - 1, f"sigma={sigma} timing passes")
    res = report(args, rows, model, ref)
    if args.scaling > 0:
        res["scaling"] = scaling(args, model if args.surface == "collision" else
                                 RobotModel.from_urdf(path, surface="collision"))
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
        print(f"wrote {args.json}")
    return 0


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


def stream_row(loc: Localizer, c: dict, tau0: np.ndarray, p_W: np.ndarray, sigma: float,
               trial: int, link: str, body: str, face: int, args) -> dict:
    """The particle filter fed ``args.stream`` samples of one contact (same q, fresh noise
    each, the first one the single-shot's τ's noise law) through ``loc.update``: accuracy of
    the last estimate, latency per sample (the cost of one update)."""
    n = loc.model.n_joints
    rng = np.random.default_rng([args.seed, int(round(sigma * 1e6)), trial, 1])
    loc.reset()
    ms = cpu = 0.0
    for _ in range(args.stream):
        tau = tau0 + rng.normal(scale=sigma, size=n)
        t, tc = time.perf_counter(), time.process_time()
        est = loc.update(c["q"], tau)
        ms += 1e3 * (time.perf_counter() - t)
        cpu += 1e3 * (time.process_time() - tc)
    loc.reset()
    return dict(sigma=sigma, trial=trial, strategy=f"particle-stream{args.stream}", link=link,
                ok=est.best.link == link, ok_opt=est.best.link == link, beyond=False,
                err=1e3 * float(np.linalg.norm(est.best.point_world - p_W)),
                cov=est.region.contains_face(body, face), size=est.region.count,
                poss=est.region.possible, ms=ms / args.stream, cpu=cpu / args.stream,
                solves=est.stats["nnls_solves"], r2=est.best.residual,
                ms_min=ms / args.stream, cpu_min=cpu / args.stream, control=float("nan"))


def report(args, rows, model, ref) -> dict:
    res: dict = {"robot": args.robot, "seed": args.seed, "trials": args.trials,
                 "noise": args.noise, "strategies": {}, "links": {}, "by_noise": {}}
    links = [str(x) for x in dict.fromkeys(ref._link_names)]
    main_sigma = 0.05 if 0.05 in args.noise else args.noise[0]
    strats = list(dict.fromkeys(r["strategy"] for r in rows))
    for sigma in args.noise:
        print(f"\n== sigma = {sigma} N·m ==")
        print(f"{'strategy':17s} {'link':18s} {'n':>4s} {'link%':>6s} {'opt%':>6s} {'lost%':>6s} "
              f"{'err50':>7s} {'err90':>7s} {'cov%':>6s} {'region':>7s} {'poss':>7s}")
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
                         err_mm_median=float(np.median(e)),
                         err_mm_p90=float(np.percentile(e, 90)),
                         coverage_pct=_pct([r["cov"] for r in R]),
                         region_median=float(np.median([r["size"] for r in R])),
                         possible_median=float(np.median([r["poss"] for r in R])))
                by.setdefault(s, {})[lk] = d
                if s == args.strategies[0] and sigma == main_sigma:
                    res["links"][lk] = d
                print(f"{s:17s} {lk:18s} {d['n']:4d} {d['correct_link_pct']:6.1f} "
                      f"{d['optimum_link_pct']:6.1f} {d['beyond_ranking_pct']:6.1f} "
                      f"{d['err_mm_median']:7.1f} "
                      f"{d['err_mm_p90']:7.1f} {d['coverage_pct']:6.1f} "
                      f"{d['region_median']:7.0f} {d['possible_median']:7.0f}")
            R = [r for r in rows if r["sigma"] == sigma and r["strategy"] == s]
            if R:
                tot = dict(correct_link_pct=_pct([r["ok"] for r in R]),
                           optimum_link_pct=_pct([r["ok_opt"] for r in R]),
                           beyond_ranking_pct=_pct([r["beyond"] for r in R]),
                           coverage_pct=_pct([r["cov"] for r in R]))
                by.setdefault(s, {})["all"] = tot
                print(f"{s:17s} {'(all)':18s} {len(R):4d} {tot['correct_link_pct']:6.1f} "
                      f"{tot['optimum_link_pct']:6.1f} {tot['beyond_ranking_pct']:6.1f} {'':7s} "
                      f"{'':7s} {tot['coverage_pct']:6.1f}")
    print(f"\n== strategies (all noise levels; wall clock, and CPU time of this process: the "
          f"cores are shared; best: each hierarchical query's least CPU time over "
          f"{args.passes} passes, the others timed once) ==\n"
          f"{'strategy':17s} {'n':>5s} {'lat50 ms':>9s} {'lat99 ms':>9s} "
          f"{'cpu50 ms':>9s} {'cpu99 ms':>9s} {'best50':>7s} {'best99':>7s} {'solves50':>9s} "
          f"{'solves99':>9s}")
    for s in strats:
        R = [r for r in rows if r["strategy"] == s]
        ms = np.array([r["ms"] for r in R])
        cpu = np.array([r["cpu"] for r in R])
        sol = np.array([r["solves"] for r in R])
        best = np.array([r["cpu_min"] for r in R])
        d = dict(latency_ms_median=float(np.median(ms)),
                 latency_ms_p99=float(np.percentile(ms, 99)),
                 cpu_ms_median=float(np.median(cpu)), cpu_ms_p99=float(np.percentile(cpu, 99)),
                 cpu_ms_best_median=float(np.median(best)),
                 cpu_ms_best_p99=float(np.percentile(best, 99)),
                 solves_median=float(np.median(sol)), solves_p99=float(np.percentile(sol, 99)),
                 n=len(R))
        res["strategies"][s] = d
        print(f"{s:17s} {len(R):5d} {d['latency_ms_median']:9.2f} {d['latency_ms_p99']:9.2f} "
              f"{d['cpu_ms_median']:9.2f} {d['cpu_ms_p99']:9.2f} {d['cpu_ms_best_median']:7.2f} "
              f"{d['cpu_ms_best_p99']:7.2f} {d['solves_median']:9.0f} {d['solves_p99']:9.0f}")
        for sigma in args.noise:
            S = [r for r in R if r["sigma"] == sigma]
            if len(args.noise) > 1 and S:
                ms = np.array([r["ms"] for r in S])
                cpu = np.array([r["cpu"] for r in S])
                sol = np.array([r["solves"] for r in S])
                best = np.array([r["cpu_min"] for r in S])
                print(f"  sigma {sigma:<9g} {len(S):5d} {np.median(ms):9.2f} "
                      f"{np.percentile(ms, 99):9.2f} {np.median(cpu):9.2f} "
                      f"{np.percentile(cpu, 99):9.2f} {np.median(best):7.2f} "
                      f"{np.percentile(best, 99):7.2f} {np.median(sol):9.0f} "
                      f"{np.percentile(sol, 99):9.0f}")
        ctl = np.array([r["control"] for r in R if r["control"] == r["control"]])
        if len(ctl):
            # the same fixed work every time: its tail is the machine's interference
            d["control_cpu_ms_median"] = float(np.median(ctl))
            d["control_cpu_ms_p99"] = float(np.percentile(ctl, 99))
            d["control_over_10ms"] = int((ctl > 10.0).sum())
            first = np.array([r["cpu"] for r in R if r["control"] == r["control"]])
            d["over_10ms"] = int((first > 10.0).sum())
            print(f"  control: {CONTROL_MS:g} ms of fixed work timed after each query: CPU median "
                  f"{d['control_cpu_ms_median']:.2f} ms, p99 {d['control_cpu_ms_p99']:.2f} ms, "
                  f"over 10 ms {d['control_over_10ms']} of {len(ctl)} (the queries' first "
                  f"pass: {d['over_10ms']} of {len(first)})")
    if "hierarchical" in args.strategies and "brute-force" in args.strategies:
        H = {(r["sigma"], r["trial"]): r for r in rows if r["strategy"] == "hierarchical"}
        B = [r for r in rows if r["strategy"] == "brute-force"]
        agree = [abs(H[(b["sigma"], b["trial"])]["r2"] - b["r2"]) <= 1e-9 * max(1.0, b["r2"])
                 for b in B]
        res["agreement_pct"] = _pct(agree)
        # the answer (best, after the single-point refinement): the same in both searches
        same = [abs(H[(b["sigma"], b["trial"])]["r2_best"] - b["r2_best"])
                <= 1e-9 * max(1.0, b["r2_best"]) for b in B]
        res["answer_agreement_pct"] = _pct(same)
        ratio = res["strategies"]["brute-force"]["latency_ms_median"] / \
            res["strategies"]["hierarchical"]["latency_ms_median"]
        sratio = res["strategies"]["brute-force"]["solves_median"] / \
            res["strategies"]["hierarchical"]["solves_median"]
        cratio = res["strategies"]["brute-force"]["cpu_ms_median"] / \
            res["strategies"]["hierarchical"]["cpu_ms_median"]
        res["speedup_median"] = ratio
        res["cpu_speedup_median"] = cratio
        res["solve_ratio_median"] = sratio
        print(f"hierarchical = brute-force optimum (1e-9 rel) in {res['agreement_pct']:.2f} % of "
              f"{len(B)} trials; median time ratio brute/hier {ratio:.1f}x (CPU {cratio:.1f}x), "
              f"NNLS-solve ratio {sratio:.0f}x (same run); answers (est.best residual) "
              f"equal in {res['answer_agreement_pct']:.2f} %")
        cert = [r["certified"] for r in rows if r["strategy"] == "hierarchical"
                and r["certified"] == r["certified"]]
        if cert:
            res["refine_certified_pct"] = _pct(cert)
            print(f"hierarchical: best single-point fit certified over every face in "
                  f"{res['refine_certified_pct']:.1f} % of {len(cert)} trials")
    plot(args, rows, links, main_sigma)
    return res


def plot(args, rows, links, sigma) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = args.strategies[0]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for lk in links:
        e = np.sort([r["err"] for r in rows if r["strategy"] == s and r["sigma"] == sigma
                     and r["link"] == lk])
        if len(e):
            ax.plot(e, np.arange(1, len(e) + 1) / len(e), label=lk)
    ax.set_xscale("log")
    ax.set_xlabel("position error (mm)")
    ax.set_ylabel("fraction of trials")
    ax.set_title(f"{args.robot}: {s}, sigma = {sigma} N·m")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.plot, dpi=120)
    plt.close(fig)
    print(f"wrote {args.plot}")


def scaling(args, base: RobotModel) -> list[dict]:
    out = []
    print(f"\n== scaling (collision meshes subdivided; hygiene off; {args.scaling} queries, "
          f"{args.scaling_brute} for brute force; sigma 0.05) ==\n{'faces/link':>10s} "
          f"{'strategy':13s} {'lat50 ms':>9s} {'cpu50 ms':>9s} {'solves50':>9s} {'prep s':>7s}",
          flush=True)
    for target in args.scaling_sizes:
        m = subdivide_model(base, target)
        per_link = int(np.median([b.n_faces for b in m.bodies]))
        rng = np.random.default_rng([args.seed, target])
        locs, prep = {}, {}
        for s in args.strategies:
            if s == "particle":
                continue  # a baseline of its own; its cost does not scale with faces
            t0 = time.perf_counter()
            locs[s] = Localizer(m, noise_std=0.05, strategy=s, hygiene=False)
            prep[s] = time.perf_counter() - t0
        ref = next(iter(locs.values()))
        cs = sample_contacts(ref, args.scaling, rng)
        for loc in locs.values():
            c = cs[0]
            loc.localize(c["q"], truth_tau(m, c, int(ref.index.bodies[c["bi"]]))[0], force=True)
        taus = [truth_tau(m, c, int(ref.index.bodies[c["bi"]]))[0]
                + rng.normal(scale=0.05, size=m.n_joints) for c in cs]
        for s, loc in locs.items():
            ms, cpu, sol = [], [], []
            n_q = args.scaling_brute if s == "brute-force" else len(cs)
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
            print(f"{per_link:10d} {s:13s} {d['latency_ms_median']:9.2f} "
                  f"{d['cpu_ms_median']:9.2f} {d['solves_median']:9.0f} {prep[s]:7.1f}",
                  flush=True)
    for s in dict.fromkeys(d["strategy"] for d in out):
        S = [d for d in out if d["strategy"] == s]
        if len(S) > 1:
            print(f"{s}: latency growth {S[0]['faces']} -> {S[-1]['faces']} faces/link: "
                  f"{S[-1]['latency_ms_median'] / S[0]['latency_ms_median']:.1f}x wall, "
                  f"{S[-1]['cpu_ms_median'] / S[0]['cpu_ms_median']:.1f}x CPU, "
                  f"{S[-1]['solves_median'] / S[0]['solves_median']:.1f}x solves")
    return out
