"""``touchloc bench mesh``: prints :func:`touchloc.bench.mesh.run`'s tables."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from touchloc.bench.motion import STREAM_MOTION, STREAM_MOTION_DOC
from touchloc.cli._common import nonnegative_int, positive_int, write_text

HELP = "contact localization on mesh arms: accuracy, latency and scaling per strategy"
STRATS = ("hierarchical", "brute-force", "particle")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="panda",
                        help="panda | curved | planar | kuka | pybullet-panda | xarm6 (the last "
                             "three from pybullet_data) | path to a robot.yaml or a URDF")
    parser.add_argument("--surface", default=None, choices=("visual", "collision"),
                        help="meshes to localize on (default: the robot.yaml's bench.surface; "
                             "visual)")
    parser.add_argument("--noise", type=float, nargs="+", default=[0.01, 0.05, 0.2],
                        help="torque noise std levels, N·m")
    parser.add_argument("--trials", type=positive_int, default=500,
                        help="contacts per noise level")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--strategies", nargs="+", default=list(STRATS), choices=STRATS)
    parser.add_argument("--brute-trials", type=nonnegative_int, default=None,
                        help="brute force on only the first N trials per noise level")
    parser.add_argument("--scaling", type=nonnegative_int, default=20,
                        help="queries per size in the scaling table (0: skip it)")
    parser.add_argument("--scaling-sizes", type=positive_int, nargs="+",
                        default=[1000, 10000, 100000])
    parser.add_argument("--scaling-brute", type=nonnegative_int, default=5,
                        help="brute-force queries per size in the scaling table (it is slow)")
    parser.add_argument("--stream", type=nonnegative_int, default=10,
                        help="also report every strategy after this many streamed samples "
                             "of each contact, fed through loc.update after loc.reset() "
                             "(rows STRATEGY-streamK; 0: skip). The contact persists while "
                             "the arm moves: " + STREAM_MOTION_DOC.replace("%", "%%"))
    parser.add_argument("--stream-motion", type=float, nargs=2, metavar=("LO", "HI"),
                        default=list(STREAM_MOTION),
                        help="a streamed contact's total joint motion (rad, max-abs joint "
                             "change from its first sample to its last), uniform in [LO, HI] "
                             "(e.g. 0.1 0.1: every contact moved 0.1 rad)")
    parser.add_argument("--select", default=None, choices=("evidence", "residual"),
                        help="localizer link choice (default: its own)")
    parser.add_argument("--interleave", action="store_true",
                        help="time the strategies interleaved per trial (each query then "
                             "runs after the others' cache traffic) instead of one pass per "
                             "strategy over the same trials")
    parser.add_argument("--passes", type=positive_int, default=3,
                        help="timing passes of the hierarchical search over the same trials: "
                             "each query's latency is also reported as its least over the "
                             "passes (the machine's interference removed, caches as cold as "
                             "in the first pass); a fixed compiled workload timed beside "
                             "every query shows that interference (1: first pass only)")
    parser.add_argument("--robot-options", action="store_true",
                        help="build the model with the robot.yaml's localizer options in_plane "
                             "and edges, as the recovery envs do (the planar arm: only faces "
                             "facing within 30 deg of its plane, and edge fans); contacts are "
                             "then drawn on those faces")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--plot", type=Path, default=Path("bench_mesh_cdf.png"),
                        help="PNG of the position error's distribution per link")


def run(args: argparse.Namespace) -> int:
    from touchloc.bench import mesh

    cfg = mesh.MeshBench(
        robot=args.robot, surface=args.surface, noise=tuple(args.noise), trials=args.trials,
        seed=args.seed, strategies=tuple(args.strategies), brute_trials=args.brute_trials,
        scaling=args.scaling, scaling_sizes=tuple(args.scaling_sizes),
        scaling_brute=args.scaling_brute, stream=args.stream,
        stream_motion=tuple(args.stream_motion), select=args.select,
        interleave=args.interleave, passes=args.passes, robot_options=args.robot_options,
        plot=args.plot)
    path = mesh.robot_path(cfg.robot)
    print(f"touchloc bench mesh: robot {cfg.robot} ({path}), surface {cfg.surface}, "
          f"seed {cfg.seed}, trials {cfg.trials}, noise {list(cfg.noise)}", flush=True)
    res = mesh.run(cfg)
    print_report(res, mesh.CONTROL_MS)
    print(f"wrote {args.plot}")
    if "scaling" in res:
        print_scaling(res["scaling"], cfg)
    if args.json:
        write_text(args.json, json.dumps(res, indent=1))
        print(f"wrote {args.json}")
    return 0


def print_report(res: dict, control_ms: float) -> None:
    m = res["model"]
    if m.get("options"):
        print(f"  model options (robot.yaml localizer): {m['options']}")
    print(f"  {m['faces']} faces, {m['joints']} joints; preparation (trees/hygiene, cached on "
          f"disk) {m['preparation_s']:.1f} s; dropped buried faces: {m['dropped_buried']}")
    for sigma, by in res["by_noise"].items():
        print(f"\n== sigma = {sigma} N·m ==")
        print(f"{'strategy':23s} {'link':18s} {'n':>4s} {'link%':>6s} {'opt%':>6s} "
              f"{'lost%':>6s} {'err50':>7s} {'err90':>7s} {'in5%':>6s} {'cov%':>6s} "
              f"{'region':>7s} {'poss':>7s} {'fused':>5s}")
        for s, per_link in by.items():
            for lk, d in per_link.items():
                if lk == "all":
                    continue
                fused = f"{d['n_samples_median']:5.0f}" if "n_samples_median" in d else ""
                print(f"{s:23s} {lk:18s} {d['n']:4d} {d['correct_link_pct']:6.1f} "
                      f"{d['optimum_link_pct']:6.1f} {d['beyond_ranking_pct']:6.1f} "
                      f"{d['err_mm_median']:7.1f} {d['err_mm_p90']:7.1f} "
                      f"{d['within5_pct']:6.1f} {d['coverage_pct']:6.1f} "
                      f"{d['region_median']:7.0f} {d['possible_median']:7.0f} {fused}")
            if "all" in per_link:
                t = per_link["all"]
                print(f"{s:23s} {'(all)':18s} {t['n']:4d} {t['correct_link_pct']:6.1f} "
                      f"{t['optimum_link_pct']:6.1f} {t['beyond_ranking_pct']:6.1f} {'':7s} "
                      f"{'':7s} {t['within5_pct']:6.1f} {t['coverage_pct']:6.1f}")
    if "stream" in res:
        st = res["stream"]
        print(f"\n(STRATEGY-stream{st['samples']}: {st['samples']} samples of each contact "
              f"through loc.update, the arm moving {st['motion_rad'][0]:g}-"
              f"{st['motion_rad'][1]:g} rad (max-abs joint change) over them; the last "
              f"estimate against the point at the last sample it fuses; lost% against the "
              f"fused "
              f"truth floor; fused: median samples the estimate fuses)")
    print(f"\n== strategies (all noise levels; wall clock, and CPU time of this process: the "
          f"cores are shared; best: each hierarchical query's least CPU time over "
          f"{res['passes']} passes, the others timed once; streamed rows: per update, over "
          f"every update) ==\n"
          f"{'strategy':23s} {'n':>5s} {'lat50 ms':>9s} {'lat99 ms':>9s} "
          f"{'cpu50 ms':>9s} {'cpu99 ms':>9s} {'best50':>7s} {'best99':>7s} {'solves50':>9s} "
          f"{'solves99':>9s}")

    def line(label: str, d: dict) -> str:
        return (f"{label:23s} {d['n']:5d} {d['latency_ms_median']:9.2f} "
                f"{d['latency_ms_p99']:9.2f} {d['cpu_ms_median']:9.2f} {d['cpu_ms_p99']:9.2f} "
                f"{d['cpu_ms_best_median']:7.2f} {d['cpu_ms_best_p99']:7.2f} "
                f"{d['solves_median']:9.0f} {d['solves_p99']:9.0f}")

    for s, d in res["strategies"].items():
        print(line(s, d))
        for sigma, t in d.get("by_noise", {}).items():
            print(line(f"  sigma {sigma:<9s}", t))
        if "most_samples" in d:
            print(f"  updates fusing {d['most_samples']} samples (the most): "
                  f"{d['most_samples_updates']} of {d['updates']}, best CPU median "
                  f"{d['most_samples_cpu_ms_best_median']:.2f} ms, p99 "
                  f"{d['most_samples_cpu_ms_best_p99']:.2f} ms")
        if "control_n" in d:
            print(f"  control: {control_ms:g} ms of fixed work timed after each query: CPU "
                  f"median {d['control_cpu_ms_median']:.2f} ms, p99 "
                  f"{d['control_cpu_ms_p99']:.2f} ms, over 10 ms {d['control_over_10ms']} of "
                  f"{d['control_n']} (the queries' first pass: {d['over_10ms']} of "
                  f"{d['control_n']})")
    if "agreement_pct" in res:
        print(f"hierarchical = brute-force optimum (1e-9 rel) in {res['agreement_pct']:.2f} % of "
              f"{res['agreement_n']} trials; median time ratio brute/hier "
              f"{res['speedup_median']:.1f}x (CPU {res['cpu_speedup_median']:.1f}x), "
              f"NNLS-solve ratio {res['solve_ratio_median']:.0f}x (same run); answers "
              f"(est.best residual) equal in {res['answer_agreement_pct']:.2f} %")
        if "stream_agreement_pct" in res:
            print(f"fused (streamed) hierarchical = fused brute-force optimum (1e-9 rel) in "
                  f"{res['stream_agreement_pct']:.2f} % of {res['stream_agreement_n']} trials; "
                  f"answers (same face, or est.best residual equal) in "
                  f"{res['stream_answer_agreement_pct']:.2f} %")
        if "refine_certified_pct" in res:
            print(f"hierarchical: best single-point fit certified over every face in "
                  f"{res['refine_certified_pct']:.1f} % of {res['refine_certified_n']} trials")


def print_scaling(out: list[dict], cfg) -> None:
    print(f"\n== scaling (collision meshes subdivided; hygiene off; {cfg.scaling} queries, "
          f"{cfg.scaling_brute} for brute force; sigma 0.05) ==\n{'faces/link':>10s} "
          f"{'strategy':13s} {'lat50 ms':>9s} {'cpu50 ms':>9s} {'solves50':>9s} {'prep s':>7s}")
    for d in out:
        print(f"{d['faces']:10d} {d['strategy']:13s} {d['latency_ms_median']:9.2f} "
              f"{d['cpu_ms_median']:9.2f} {d['solves_median']:9.0f} {d['preparation_s']:7.1f}")
    for s in dict.fromkeys(d["strategy"] for d in out):
        S = [d for d in out if d["strategy"] == s]
        if len(S) > 1:
            print(f"{s}: latency growth {S[0]['faces']} -> {S[-1]['faces']} faces/link: "
                  f"{S[-1]['latency_ms_median'] / S[0]['latency_ms_median']:.1f}x wall, "
                  f"{S[-1]['cpu_ms_median'] / S[0]['cpu_ms_median']:.1f}x CPU, "
                  f"{S[-1]['solves_median'] / S[0]['solves_median']:.1f}x solves")
