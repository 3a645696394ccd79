"""touchloc sweep: a 2 x 2 grid (configs x seeds) on a local Ray with 2 CPUs, end to end, and
touchloc compare reading the sweep directory."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from touchloc.cli import main
from touchloc.training import sweep

ENV = "touchloc/PlanarArmRecovery-v0"


def test_grid_and_run_names():
    assert sweep.grid({"a": [1, 2], "b": ["x"]}) == [{"a": 1, "b": "x"}, {"a": 2, "b": "x"}]
    assert sweep.grid({}) == [{}]
    with pytest.raises(ValueError, match="'a'"):
        sweep.grid({"a": []})
    assert sweep.run_name(ENV, "PPO", {"learning_rate": 0.001}, 3) == \
        "PlanarArmRecovery-v0-ppo-learning_rate=0.001-s3"


def test_missing_ray_is_one_line_naming_the_extra(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now fails as if not installed
    assert main(["sweep", "--env", ENV, "--seeds", "1", "--timesteps", "64",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'ray'" in err and "touchloc[sweep]" in err, err


def test_bad_swept_key_fails_before_ray_starts(capsys, tmp_path):
    pytest.importorskip("stable_baselines3")
    assert main(["sweep", "--env", ENV, "--config", "none", "--seeds", "1", "--timesteps", "64",
                 "--set", "learning_rat=1e-3,1e-4", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "learning_rat" in err, err
    assert not (tmp_path / "summary.json").exists()


def test_no_cluster_at_the_address_is_one_line(capsys, tmp_path):
    import socket

    pytest.importorskip("stable_baselines3")
    with socket.socket() as sock:  # a port nothing listens on: bound, never listening
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        assert main(["sweep", "--env", ENV, "--config", "none", "--seeds", "1", "--timesteps",
                     "64", "--out", str(tmp_path), "--address", f"127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"no Ray cluster answers at 127.0.0.1:{port}" in err


def test_sweep_2x2_on_local_ray_then_compare(tmp_path, capsys):
    """Four trials (two learning rates x seeds 0, 1), tiny budgets: every (config, seed) ran
    once into its own run directory, which records that config and seed; the summary's final
    success is the run's own last evaluation; compare groups the trials by config."""
    pytest.importorskip("ray.tune")
    pytest.importorskip("stable_baselines3")
    import yaml

    out = tmp_path / "sweep"
    argv = ["sweep", "--env", ENV, "--config", "none", "--seeds", "2",
            "--set", "learning_rate=1e-3,3e-4", "--set", "n_steps=32", "--set", "batch_size=32",
            "--set", "n_epochs=1", "--timesteps", "64", "--eval-episodes", "1", "--cpus", "2",
            "--out", str(out)]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    trials = summary["trials"]
    assert sorted((t["config"]["learning_rate"], t["seed"]) for t in trials) == \
        [(3e-4, 0), (3e-4, 1), (1e-3, 0), (1e-3, 1)]
    dirs = {t["run_dir"] for t in trials}
    assert len(dirs) == 4
    for t in trials:
        assert t["status"] == "ok"
        run = out / "runs" / sweep.run_name(ENV, "ppo", t["config"], t["seed"])
        assert str(run.resolve()) == t["run_dir"]
        resolved = yaml.safe_load((run / "config.yaml").read_text())
        assert resolved["seed"] == t["seed"] and resolved["learning_rate"] == \
            t["config"]["learning_rate"] and resolved["n_envs"] == 1
        ev = np.load(run / "evaluations.npz")
        assert t["final_success"] == pytest.approx(float(ev["successes"][-1].mean()))
        assert t["final_mean_reward"] == pytest.approx(float(ev["results"][-1].mean()), abs=1e-3)
    capsys.readouterr()
    assert main(["compare", str(out)]) == 0
    text = capsys.readouterr().out
    rows = json.loads((out / "compare.json").read_text())
    assert len(rows) == 2 and all(sorted(r["seeds"]) == [0, 1] for r in rows)
    assert "learning_rate=0.001" in text and "learning_rate=0.0003" in text
    assert (out / "curves.png").stat().st_size > 0


def test_learning_curves_are_each_configs_seeds_at_common_steps(tmp_path):
    """Mean and range over seeds at the steps every seed evaluated; a failed trial is
    missing, not a zero."""
    def run(name, steps, success):
        d = tmp_path / name
        d.mkdir()
        (d / "metrics.json").write_text(json.dumps(
            {"eval_timesteps": steps, "eval_success_rate": success}))
        return str(d)

    trials = [
        {"config": {"localization": "none"}, "seed": 0, "status": "ok",
         "run_dir": run("n0", [10, 20, 30], [0.0, 0.1, 0.2])},
        {"config": {"localization": "none"}, "seed": 1, "status": "ok",
         "run_dir": run("n1", [10, 20], [0.2, 0.5])},
        {"config": {"localization": "none"}, "seed": 2, "status": "error", "run_dir": None},
        {"config": {"localization": "estimate"}, "seed": 0, "status": "ok",
         "run_dir": run("e0", [10, 20], [0.5, 0.9])},
    ]
    summary = {"env": ENV, "algo": "ppo", "trials": trials}
    none, est = sweep.learning_curves(summary)
    assert none["config"] == {"localization": "none"} and none["missing"] == 1
    assert none["timesteps"] == [10, 20] and none["seeds"] == [0, 1]
    np.testing.assert_allclose(none["mean"], [0.1, 0.3])
    np.testing.assert_allclose(none["low"], [0.0, 0.1])
    np.testing.assert_allclose(none["high"], [0.2, 0.5])
    np.testing.assert_allclose(est["mean"], [0.5, 0.9])
    path = sweep.plot_curves(summary, tmp_path / "c.png", references={"reflex": 0.4})
    assert path.stat().st_size > 0


def test_heldout_pools_each_configs_seeds_and_reuses_kept_evaluations(tmp_path, capsys):
    """Kept held-out files are read, not re-run (these runs have no model to run); the pooled
    rate is over every seed's episodes; compare prints and writes the table."""
    trials = []
    for loc, seed, outcomes in (("none", 0, ["success", "damage"]),
                                ("none", 1, ["success", "success"]),
                                ("estimate", 0, ["success", "success"])):
        d = tmp_path / "runs" / f"{loc}-{seed}"
        d.mkdir(parents=True)
        (d / "metrics.json").write_text(json.dumps({"eval_timesteps": [8],
                                                    "eval_success_rate": [0.5]}))
        sweep.heldout_path(d, 2, 500).write_text(json.dumps({"outcomes": outcomes}))
        trials.append({"config": {"localization": loc}, "seed": seed, "status": "ok",
                       "run_dir": str(d), "final_success": 0.5, "final_mean_reward": 0.0,
                       "eval_episodes": 2})
    summary = {"env": ENV, "algo": "ppo", "timesteps": 8, "seeds": [0, 1], "trials": trials}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    none, est = sweep.heldout(summary, 2, 500, progress=False)
    assert none["success"] == [0.5, 1.0] and none["pooled_success"] == pytest.approx(0.75)
    assert none["pooled_episodes"] == 4 and none["pooled_ci95"][0] < 0.75 < none["pooled_ci95"][1]
    assert est["pooled_success"] == 1.0
    (tmp_path / "heldout-stop-s500-n2.json").write_text(
        json.dumps({"outcomes": ["damage", "success"]}))
    assert main(["compare", str(tmp_path), "--heldout", "2", "--heldout-seed", "500",
                 "--baselines", "stop"]) == 0
    out = capsys.readouterr().out
    assert "75.0 %" in out and "episodes 500–501" in out
    assert "| baseline=stop | 1 | 50.0 % |" in out
    rows = json.loads((tmp_path / "heldout.json").read_text())
    assert [r["pooled_episodes"] for r in rows] == [4, 2, 2]
    assert main(["compare", "--env", ENV, "--heldout", "2"]) == 2
    assert main(["compare", str(tmp_path), "--baselines", "stop"]) == 2
    assert main(["compare", str(tmp_path), "--heldout", "2", "--baselines", "magic"]) == 2
