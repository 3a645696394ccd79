"""``touchloc bench mesh`` (the CLI over :mod:`touchloc.bench.mesh`) on a tiny run: the table's
rows and the JSON keys."""

from __future__ import annotations

import json

from touchloc.bench import mesh as bench_mesh
from touchloc.cli import main

# the curved arm's links moved by at least 6 joints: a contact there is determined by τ
UNIQUE = ("link6", "link7")


def test_bench_mesh_small_run(tmp_path, capsys):
    """Seed 5's 4 contacts per level fall on links 4-7; at a near-zero noise (0.001 N·m, the
    least the localizer takes) the bench must find the determined ones to within a
    millimetre, and every other miss must be an exact tie no ranking can avoid or an answer
    whose refinement could not certify itself (its relaxed top were all faces of a family
    that no single point fits, so the true face, ranked below them, was never refined)."""
    out = tmp_path / "bench.json"
    assert main(["bench", "mesh", "--robot", "curved", "--surface", "collision", "--noise",
                 "0.001", "0.05", "--seed", "5", "--trials", "4", "--scaling", "0",
                 "--stream", "3", "--strategies", "hierarchical", "brute-force", "particle",
                 "--json", str(out), "--plot", str(tmp_path / "cdf.png")]) == 0
    res = json.loads(out.read_text())
    for s in ("hierarchical", "brute-force", "particle", "particle-stream3"):
        d = res["strategies"][s]
        assert d["n"] == 8 and d["latency_ms_median"] > 0 and d["solves_median"] > 0
    assert res["agreement_pct"] == 100.0
    h = res["strategies"]["hierarchical"]
    # each query's least time over the passes can only undercut its first pass
    assert 0 < h["cpu_ms_best_median"] <= h["cpu_ms_median"]
    assert h["cpu_ms_best_p99"] <= h["cpu_ms_p99"]
    # the control workload (2 ms of CPU, calibrated at start) ran after every hierarchical
    # query (default 3 passes); CPU time, unlike wall time, hardly feels the other processes
    assert 1.0 < h["control_cpu_ms_median"] < 5.0
    # every strategy streamed: the same 3 samples of each contact, timed per update
    for s in ("hierarchical", "brute-force", "particle"):
        d = res["strategies"][f"{s}-stream3"]
        assert d["updates"] == 3 * 8 and 0 < d["cpu_ms_best_median"] <= d["cpu_ms_median"]
        per_link = res["by_noise"]["0.05"][f"{s}-stream3"]
        for link, v in per_link.items():
            if link == "all":
                continue
            assert {"correct_link_pct", "err_mm_median", "beyond_ranking_pct", "within5_pct",
                    "region_median", "n_samples_median", "restarted_pct"} <= set(v), (s, link)
            assert 1 <= v["n_samples_median"] <= 3
    assert res["stream_agreement_n"] == 8 and res["stream_agreement_pct"] == 100.0
    assert res["stream_answer_agreement_pct"] == 100.0 and res["stream_disagreements"] == []
    assert res["stream"]["samples"] == 3 and res["stream"]["motion_rad"] == [0.02, 0.1]
    quiet = res["by_noise"]["0.001"]
    for s in ("hierarchical", "brute-force"):
        links = {k: v for k, v in quiet[s].items() if k != "all"}
        assert set(UNIQUE) <= set(links), links
        for link in UNIQUE:
            assert links[link]["correct_link_pct"] == 100.0, (s, link, links[link])
            assert links[link]["err_mm_p90"] < 1.0, (s, link, links[link])
        for link, d in links.items():
            assert d["correct_link_pct"] + d["beyond_ranking_pct"] \
                + d["uncertified_miss_pct"] == 100.0, (s, link, d)
            assert d["coverage_pct"] == 100.0, (s, link, d)  # the truth is in the region
    for d in res["links"].values():
        assert {"correct_link_pct", "err_mm_median", "err_mm_p90", "coverage_pct"} <= set(d)
    text = capsys.readouterr().out
    assert "particle-stream3" in text and "NNLS-solve ratio" in text
    assert "hierarchical-stream3" in text and "brute-force-stream3" in text
    assert "fused (streamed) hierarchical = fused brute-force optimum" in text


def test_truth_floor_bounds_the_true_fit():
    """The floor is the best fit at the true point with any force: zero on noise-free τ, and
    never above the residual of the true force itself."""
    import numpy as np

    from touchloc.localize import Localizer, RobotModel
    from touchloc.meshes import urdf_path

    model = RobotModel.from_urdf(urdf_path("curved"), surface="collision")
    loc = Localizer(model, noise_std=0.05)
    rng = np.random.default_rng(3)
    for c in bench_mesh.sample_contacts(loc, 20, rng):
        k = int(loc.index.bodies[c["bi"]])
        tau0, _ = bench_mesh.truth_tau(model, c, k)
        assert bench_mesh.truth_floor(model, c, k, tau0, 0.05) < 1e-12
        tau = tau0 + rng.normal(scale=0.05, size=model.n_joints)
        floor = bench_mesh.truth_floor(model, c, k, tau, 0.05)
        assert 0.0 <= floor <= np.sum(((tau - tau0) / 0.05) ** 2) + 1e-9


def test_stream_moves_the_arm_with_the_contact_fixed_on_the_body():
    """A streamed contact: q moves along one line by 0.02-0.1 rad (max-abs joint change) within
    the limits, and every noise-free τ is Jᵀf of the same body-frame point and force direction
    at that q, with the translational Jacobian of :mod:`touchloc.localize.kinematics` (checked
    against PyBullet's in tests/test_kinematics.py), not the bench's own wrench maps; the
    force's factor stays in [0.5, 1.5] and each τ has fresh noise; a seed replays its stream."""
    import numpy as np

    from touchloc.localize import Localizer, RobotModel
    from touchloc.localize.kinematics import forward_kinematics, point_jacobian
    from touchloc.meshes import urdf_path

    model = RobotModel.from_urdf(urdf_path("curved"), surface="collision")
    loc = Localizer(model, noise_std=0.05, warm_up=False)
    lo, hi = bench_mesh.limits(model)
    rng = np.random.default_rng(4)
    noise = []
    for i, c in enumerate(bench_mesh.sample_contacts(loc, 12, rng)):
        k = int(loc.index.bodies[c["bi"]])
        root = model.bodies[k].root
        st = bench_mesh.stream_contact(model, c, k, 10, 0.05, np.random.default_rng([7, i]))
        Q = st["q"]
        assert np.array_equal(Q[0], c["q"])
        assert 0.02 <= st["motion"] <= 0.1
        assert np.isclose(st["motion"], np.abs(Q[-1] - Q[0]).max())
        assert np.all((Q >= lo) & (Q <= hi))
        np.testing.assert_allclose(np.diff(Q, axis=0), np.tile((Q[-1] - Q[0]) / 9, (9, 1)),
                                   atol=1e-12)
        assert np.all((st["scale"] >= 0.5) & (st["scale"] <= 1.5))
        for q, tau0, p_W, m in zip(Q, st["tau0"], st["p_W"], st["scale"]):
            X = forward_kinematics(model.chain, q)
            R_WB, p_WB = X[root, :3, :3], X[root, :3, 3]
            np.testing.assert_allclose(p_W, R_WB @ c["p_B"] + p_WB, atol=1e-12)
            J = point_jacobian(model.chain, X, root, p_W)
            np.testing.assert_allclose(tau0, J.T @ (R_WB @ (m * c["f_B"])), atol=1e-9)
        noise.append(st["tau"] - st["tau0"])
        again = bench_mesh.stream_contact(model, c, k, 10, 0.05,
                                          np.random.default_rng([7, i]))
        assert all(np.array_equal(st[x], again[x]) for x in ("q", "tau", "scale"))
    noise = np.concatenate(noise)
    assert 0.045 < noise.std() < 0.055  # fresh noise of sigma on every sample and joint
    assert len(np.unique(noise.round(12))) == noise.size


def test_link_lengths_of_the_planar_arm_are_its_unit_links():
    """meshes/planar/GEOMETRY.md: each link runs from its joint at x = 0 to the next at x = 1."""
    from touchloc.localize import RobotModel
    from touchloc.meshes import urdf_path

    model = RobotModel.from_urdf(urdf_path("planar"), surface="visual")
    lengths = bench_mesh.link_lengths(model)
    assert set(lengths) == {"link1", "link2", "link3"}
    for link, length in lengths.items():
        assert abs(length - 1.0) < 1e-9, (link, length)
