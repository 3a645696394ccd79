"""The touchloc command line: subcommands dispatch, and bad arguments fail clearly."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from touchloc.cli import main


def test_help_lists_commands_without_importing_heavy_modules():
    code = ("import sys; from touchloc.cli import build_parser; build_parser([]); "
            "print('pybullet' in sys.modules, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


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


def test_bad_arguments_exit_nonzero():
    with pytest.raises(SystemExit) as e:
        main(["bench", "paper", "--trials", "zero"])
    assert e.value.code == 2
    with pytest.raises(SystemExit, match="at least 1"):
        main(["bench", "paper", "--trials", "0"])


def test_demo_detects_localizes_recovers_and_draws(tmp_path, capsys):
    png = tmp_path / "demo.png"
    assert main(["demo", "--out", str(png)]) == 0
    out = capsys.readouterr().out
    true_line = next(line for line in out.splitlines() if "true contact" in line)
    est_line = next(line for line in out.splitlines() if "estimated contact" in line)
    assert true_line.split()[3] == est_line.split()[3]  # the same link
    assert "outcome: SUCCESS" in out
    assert png.stat().st_size > 50_000
