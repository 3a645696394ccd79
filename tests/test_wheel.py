"""A wheel built from the tree installs into a fresh venv, imports as touchloc, finds its meshes."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_installs_and_finds_meshes(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation",
         "-q", "-w", str(wheels)],
        check=True, cwd=tmp_path,
    )
    (whl,) = wheels.glob("touchloc-*.whl")
    tops = {name.split("/")[0] for name in zipfile.ZipFile(whl).namelist()}
    non_meta = {t for t in tops if not t.endswith(".dist-info")}
    assert non_meta == {"touchloc"}, f"the wheel must hold only touchloc/: {tops}"
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(whl)], check=True)
    # no dependencies are installed: the package root and its meshes must need none
    # (robot.yaml is parsed by pyyaml, a dependency: here only the files are looked for)
    probe = (
        "import touchloc, touchloc.meshes as m, re, pathlib\n"
        "assert 'site-packages' in touchloc.__file__, touchloc.__file__\n"
        "assert (m.mesh_root() / 'sensors.yaml').is_file()\n"
        "assert sorted(m.ROBOTS) == ['curved', 'panda', 'planar'], m.ROBOTS\n"
        "for name in m.ROBOTS:\n"
        "    d = m.mesh_root() / name\n"
        "    ref = re.search(r'^urdf: (\\S+)$', (d / 'robot.yaml').read_text(), re.M)[1]\n"
        "    u = d / ref\n"
        "    for ref in re.findall(r'filename=\"([^\"]+)\"', u.read_text()):\n"
        "        assert (u.parent / ref).is_file(), (name, ref)\n"
        "print('ok', sorted(m.ROBOTS))\n"
    )
    out = subprocess.run([str(py), "-c", probe], check=True, cwd=tmp_path, capture_output=True,
                         text=True)
    assert out.stdout.startswith("ok")


def test_core_imports_without_torch():
    code = ("import sys, touchloc.localize, touchloc.envs, touchloc.meshes; "
            "print('torch' in sys.modules, 'stable_baselines3' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"], "the core must not import torch"
