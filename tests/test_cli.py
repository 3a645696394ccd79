"""The touchloc command line: commands dispatch, help shows defaults, misuse fails in one line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from touchloc.cli import COMMANDS, main


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "touchloc", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_help_lists_commands_without_importing_heavy_modules():
    code = ("import sys; from touchloc.cli import build_parser; build_parser(); "
            "print('pybullet' in sys.modules, 'torch' in sys.modules, "
            "'touchloc.localize' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False", "False"]


@pytest.mark.parametrize("words", [[], ["evaluate"], ["bench", "mesh"], ["demo"]],
                         ids=lambda w: "-".join(w) or "top")
def test_help_has_no_pybullet_banner_and_shows_defaults(words):
    out = _cli(*words, "--help", timeout=60)
    assert out.returncode == 0, out.stderr
    assert "pybullet build time" not in out.stdout + out.stderr
    assert "usage: touchloc" in out.stdout
    if words == ["evaluate"]:
        assert "(default: 200)" in " ".join(out.stdout.split())  # --episodes


def test_every_command_has_help_with_defaults(capsys):
    for group, name in COMMANDS:
        words = [name] if group is None else [group, name]
        assert main([*words, "--help"]) == 0
        text = " ".join(capsys.readouterr().out.split())
        assert "(default: " in text, words


def test_version(capsys):
    from touchloc import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"touchloc {__version__}"


def test_help_lists_match_the_library():
    """The ids and names the help texts show (kept in the CLI so that --help stays fast) are
    the library's."""
    import touchloc.envs
    from touchloc.bench.mesh import STRATS
    from touchloc.cli import _common, bench_mesh
    from touchloc.training.baselines import BASELINES
    from touchloc.training.config import LOCALIZATIONS

    assert _common.ENV_IDS == touchloc.envs.ENV_IDS
    assert _common.RETREAT_IDS == touchloc.envs.RETREAT_IDS
    assert _common.BASELINES == tuple(sorted(BASELINES))
    assert set(_common.LOCALIZATIONS) == set(LOCALIZATIONS)
    assert bench_mesh.STRATS == STRATS


def test_bench_paper_json(tmp_path):
    path = tmp_path / "paper.json"
    rc = main(["bench", "paper", "--trials", "300", "--noise", "0.0", "0.05", "--json", str(path),
               "--plot", str(tmp_path / "cdf.png")])
    assert rc == 0
    doc = json.loads(path.read_text())
    assert doc["noise"] == [0.0, 0.05]
    for mode in ("paper", "constrained"):
        mis = doc["modes"][mode]["misclassification_pct"]
        assert mis[0] == 0.0 and mis[1] > 0.0  # noise-free is exact, noise costs something
        assert doc["modes"][mode]["within5_pct"][0] == 100.0
    assert doc["paper"]["misclassification_pct"][0] == 0.02
    assert (tmp_path / "cdf.png").stat().st_size > 10_000


def test_bench_env_json(tmp_path, capsys):
    path = tmp_path / "env.json"
    env_id = "touchloc/PlanarArmRecovery-v0"
    assert main(["bench", "env", "--env", env_id, "--localization", "none", "--localization",
                 "estimate", "--steps", "3", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    assert "physics" in out.splitlines()[1]  # the table's column
    doc = json.loads(path.read_text())
    assert list(doc) == [env_id]
    row = doc[env_id]
    assert set(row) == {"none", "estimate", "physics_share"}
    assert set(row["physics_share"]) == {"none", "estimate"}
    for mode in ("none", "estimate"):
        assert row[mode] > 0.0
        # stepSimulation runs inside step(), and is not all of it
        assert 0.0 < row["physics_share"][mode] < 1.0


def test_bench_index_json(tmp_path, capsys):
    path = tmp_path / "index.json"
    assert main(["bench", "index", "--robot", "planar", "--surface", "collision", "--json",
                 str(path)]) == 0
    rows = json.loads(path.read_text())
    assert len(rows) == 1 and rows[0]["robot"] == "planar" and rows[0]["faces"] == 24
    r = rows[0]
    assert r["prebuilt"] and r["cold_s"] > 0 and r["warm_s"] > 0 and r["first_ms"] > 0
    assert "planar" in capsys.readouterr().out


def _one_line_exit_2(capsys, argv: list[str], *needles: str) -> str:
    assert main(argv) == 2
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in cap.err + cap.out
    for needle in needles:
        assert needle in err, err
    return err


# misuse -> (argv, what the one line must name)
MISUSE = {
    "not-a-number": (["bench", "paper", "--trials", "zero"], "--trials", "'zero'"),
    "zero-trials": (["bench", "paper", "--trials", "0"], "--trials", "at least 1"),
    "zero-episodes": (["evaluate", "--env", "touchloc/PlanarArmRecovery-v0", "--baseline",
                       "stop", "--episodes", "0"], "--episodes", "at least 1"),
    "unknown-command": (["fly"], "invalid choice", "'fly'"),
    "unknown-baseline": (["evaluate", "--env", "touchloc/PlanarArmRecovery-v0", "--baseline",
                          "run_away"], "--baseline", "'run_away'"),
    "demo-env": (["demo", "--env", "Panda"], "unknown env id 'Panda'",
                 "touchloc/PandaRecovery-v0"),
    "evaluate-env": (["evaluate", "--env", "Panda", "--baseline", "stop"], "unknown env id"),
    "bench-mesh-robot": (["bench", "mesh", "--robot", "ur5"], "unknown robot 'ur5'", "panda"),
    "bench-mesh-stream": (["bench", "mesh", "--stream", "-1"], "--stream", "at least 0"),
    "bench-mesh-stream-motion": (["bench", "mesh", "--stream-motion", "0.1", "0.02"],
                                 "stream_motion", "0 <= lo <= hi"),
    "bench-mesh-robot-options": (["bench", "mesh", "--robot", "kuka", "--robot-options"],
                                 "robot_options needs a robot.yaml", "'kuka'"),
    "bench-env-id": (["bench", "env", "--env", "Panda", "--json", "x.json"], "unknown env id",
                     "touchloc/PandaRecovery-v0"),
    "bench-env-steps": (["bench", "env", "--steps", "0"], "--steps", "at least 1"),
    "bench-index-robot": (["bench", "index", "--robot", "ur5"], "unknown robot 'ur5'"),
    "compare-nothing": (["compare"], "--env ID", "sweep directory"),
    "compare-not-a-sweep": (["compare", "nowhere-dir"], "no sweep summary", "nowhere-dir"),
    "sweep-seeds": (["sweep", "--env", "touchloc/PlanarArmRecovery-v0", "--seeds", "0",
                     "--timesteps", "64", "--out", "x"], "--seeds", "at least 1"),
    "sweep-set": (["sweep", "--env", "touchloc/PlanarArmRecovery-v0", "--seeds", "1",
                   "--set", "lr", "--timesteps", "64", "--out", "x"], "--set", "KEY=V1,V2"),
    "bench-train-counts": (["bench", "train", "--n-envs", "1,0"], "--n-envs", "at least 1"),
}


@pytest.mark.parametrize("case", list(MISUSE))
def test_misuse_is_one_line_and_exit_2(capsys, case):
    argv, *needles = MISUSE[case]
    _one_line_exit_2(capsys, argv, *needles)


def test_evaluate_missing_policy_path(capsys, tmp_path):
    pytest.importorskip("stable_baselines3")
    missing = str(tmp_path / "nowhere")
    _one_line_exit_2(capsys, ["evaluate", "--env", "touchloc/PlanarArmRecovery-v0", "--policy",
                              missing], "no policy at", "nowhere")


def test_shipped_policy_on_the_wrong_env(capsys):
    pytest.importorskip("stable_baselines3")
    from touchloc.training.policy import shipped_policies

    if not shipped_policies("touchloc/PlanarArmRecovery-v0"):
        pytest.skip("no shipped planar policy")
    err = _one_line_exit_2(capsys, ["evaluate", "--env", "touchloc/PandaRecovery-v0",
                                    "--policy", "PlanarArmRecovery-v0-ppo", "--episodes", "1"],
                           "PlanarArmRecovery-v0", "shape")
    assert "broadcast" not in err


def test_misuse_through_the_console_entry_point():
    """The installed command itself: one line on stderr, status 2, no traceback."""
    out = _cli("demo", "--env", "Panda", timeout=120)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines()[-1].startswith("touchloc demo: unknown env id")
    assert "Traceback" not in out.stderr
    out = _cli("evaluate", "--env", "touchloc/PandaRecovery-v0", "--baseline", "stop",
               "--episodes", "0")
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_evaluate_prints_a_summary_and_writes_json(tmp_path, capsys):
    path = tmp_path / "m.json"
    assert main(["evaluate", "--env", "touchloc/PlanarArmRecovery-v0", "--baseline", "stop",
                 "--episodes", "2", "--no-progress", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    doc = json.loads(path.read_text())
    assert doc["episodes"] == 2 and doc["policy"] == "stop"
    line = next(x for x in out.splitlines() if "success rate" in x)
    assert f"{100 * doc['success_rate']:5.1f} %" in line and "of 2" in line
    lo, hi = doc["success_rate_ci95"]
    assert f"[{100 * lo:.1f}, {100 * hi:.1f}]" in line  # the Wilson interval is printed too
    assert "re-contact rate" in out and "success by touched link" in out
    # a v0 env reports no clean success and no record of the impact: null, never NaN
    text = path.read_text()
    assert "NaN" not in text
    for key in ("clean_success_rate", "clean_success_rate_ci95", "impact_peak_force_median",
                "force_at_detection_median", "detection_delay_ms_median"):
        assert key in doc and doc[key] is None, key
    assert "clean success rate" in out


def test_demo_detects_localizes_recovers_and_draws(tmp_path, capsys):
    png = tmp_path / "demo.png"
    assert main(["demo", "--out", str(png)]) == 0
    out = capsys.readouterr().out
    true_line = next(line for line in out.splitlines() if "true contact" in line)
    est_line = next(line for line in out.splitlines() if "estimated contact" in line)
    assert true_line.split()[3] == est_line.split()[3]  # the same link
    assert "outcome: SUCCESS" in out
    detected = next(line for line in out.splitlines() if line.startswith("detected at"))
    stat, thr = (float(x) for x in detected.split("statistic ")[1].rstrip(")").split(" > "))
    assert stat > thr  # read at detection, not after the episode
    link = true_line.split()[3]
    assert f"localized on {link}," in next(x for x in out.splitlines() if x.startswith("picture"))
    assert png.stat().st_size > 50_000


ZOO_CONFIG = """!!python/object/apply:collections.OrderedDict
- - - env_wrapper
    - - touchloc.training.residual.ResidualWrapper:
          base: retreat_localized
          scale: 0.5
  - - n_envs
    - 2
  - - normalize
    - dict(norm_obs=True, norm_reward=True)
  - - policy
    - MlpPolicy
"""
ZOO_ARGS = """!!python/object/apply:collections.OrderedDict
- - - algo
    - ppo
  - - env
    - touchloc/PlanarArmRecovery-v0
  - - env_kwargs
    - null
  - - gym_packages
    - - touchloc.envs
"""


def test_evaluate_reads_an_rl_zoo3_run(tmp_path, capsys):
    """An rl_zoo3 run directory (the layout ``python -m rl_zoo3.train -f logs`` writes: the
    model beside a folder with config.yml, args.yml and vecnormalize.pkl) acts like the same
    model trained by touchloc: same wrapper (obs (25,) + the planner's action), same statistics.
    Built from the shipped residual policy, so rl_zoo3 need not be installed."""
    import shutil

    import gymnasium as gym
    import numpy as np

    pytest.importorskip("stable_baselines3")
    from touchloc.training.policy import load_policy, policies_dir

    shipped = policies_dir() / "PlanarArmRecovery-v0-ppo"
    if not (shipped / "model.zip").is_file():
        pytest.skip("no shipped planar policy")
    env_id = "touchloc/PlanarArmRecovery-v0"
    run = tmp_path / "logs" / "ppo" / "touchloc-PlanarArmRecovery-v0_1"
    saved = run / "touchloc-PlanarArmRecovery-v0"
    saved.mkdir(parents=True)
    shutil.copyfile(shipped / "model.zip", run / "touchloc-PlanarArmRecovery-v0.zip")
    shutil.copyfile(shipped / "vecnormalize.pkl", saved / "vecnormalize.pkl")
    (saved / "config.yml").write_text(ZOO_CONFIG)
    (saved / "args.yml").write_text(ZOO_ARGS)

    zoo, ref = load_policy(run), load_policy(shipped)
    assert zoo.env_id == env_id and zoo.obs_shape == ref.obs_shape == (25,)
    env = gym.make(env_id)
    try:
        zoo.bind(env.unwrapped.robot_info)
        ref.bind(env.unwrapped.robot_info)
        obs, info = env.reset(seed=0)
        zoo.reset(info)
        ref.reset(info)
        for _ in range(15):
            a = ref.act(obs)
            np.testing.assert_array_equal(zoo.act(obs), a)
            obs, *_ = env.step(a)
    finally:
        env.close()
    assert main(["evaluate", "--env", env_id, "--policy", str(run), "--episodes", "1",
                 "--no-progress"]) == 0
    assert "touchloc-PlanarArmRecovery-v0_1" in capsys.readouterr().out


@pytest.mark.parametrize("given, passed", [(None, True), ("none", None), ("NONE", None),
                                           ("my.yaml", "my.yaml")])
@pytest.mark.parametrize("command", ["train", "sweep", "bench train"])
def test_config_default_is_the_shipped_config(monkeypatch, tmp_path, command, given, passed):
    """Without --config, train, sweep and bench train hand the training the shipped config
    (True), never SB3's defaults; only ``--config none`` asks for those."""
    from touchloc.bench import train as bt
    from touchloc.training import sweep
    from touchloc.training import train as tr

    seen = {}

    def fake_sweep(*args, config, **kw):
        seen["config"] = config
        return {"env": "x", "algo": "ppo", "timesteps": 1, "seeds": [0], "trials": [],
                "wall_s": 0.0}

    def fake_bench(*args, **kw):
        seen["config"] = args[6]
        return {"steps_per_s": {}, "speedup": {}}

    monkeypatch.setattr(sweep, "run_sweep", fake_sweep)
    monkeypatch.setattr(sweep, "markdown", lambda s: "")
    def fake_train(*args, config, **kw):
        seen["config"] = config
        (tmp_path / "metrics.json").write_text("{}")
        return tmp_path

    monkeypatch.setattr(bt, "run", fake_bench)
    monkeypatch.setattr(tr, "train", fake_train)
    argv = {"train": ["train", "--out", str(tmp_path)],
            "sweep": ["sweep", "--seeds", "1", "--timesteps", "64", "--out", str(tmp_path)],
            "bench train": ["bench", "train", "--timesteps", "64"]}[command]
    argv += ["--env", "touchloc/PlanarArmRetreat-v1"]
    if given is not None:
        argv += ["--config", given]
    main(argv)
    assert seen["config"] == passed
