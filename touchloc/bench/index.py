"""The search index's cold build and first query, per robot and surface.

Each row builds a :class:`~touchloc.localize.Localizer` (hierarchical, default settings) in a
fresh subprocess with an empty disk cache: ``cold_s`` is that build (hygiene, trees,
compiled kernels loaded), ``prebuilt`` whether hygiene masks shipped with touchloc were
found; ``warm_s`` the same build in a second fresh process, the cache now full; ``first_ms``
and ``second_ms`` the first two localizations in that process. :func:`write_prebuilt` writes
the hygiene masks of the shipped robots' surfaces into ``touchloc/meshes/prebuilt``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from touchloc.bench.mesh import robot_path
from touchloc.localize import RobotModel
from touchloc.localize.hierarchy import prebuilt_dir, surface_hash
from touchloc.localize.hygiene import VERSIONS as HYGIENE_VERSIONS
from touchloc.localize.hygiene import cached_buried
from touchloc.meshes import ROBOTS

_PROBE = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
from touchloc.bench.mesh import robot_path, sample_contacts, truth_tau
from touchloc.localize import Localizer, RobotModel
model = RobotModel.from_urdf(robot_path(sys.argv[1]), surface=sys.argv[2])
t1 = time.perf_counter()
loc = Localizer(model)
t2 = time.perf_counter()
rng = np.random.default_rng(0)
times = []
for c in sample_contacts(loc, 2, rng):
    k = int(loc.index.bodies[c["bi"]])
    tau = truth_tau(model, c, k)[0] + rng.normal(scale=0.05, size=model.n_joints)
    t = time.perf_counter()
    loc.localize(c["q"], tau, force=True)
    times.append(1e3 * (time.perf_counter() - t))
print(json.dumps({"model_s": t1 - t0, "build_s": t2 - t1, "first_ms": times[0],
                  "second_ms": times[1], "faces": int(model.n_faces)}))
"""


def _probe(robot: str, surface: str, cache: str) -> dict:
    env = dict(os.environ, TOUCHLOC_CACHE=cache)
    out = subprocess.run([sys.executable, "-c", _PROBE, robot, surface], env=env,
                         capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"index probe of {robot}/{surface} failed: "
                           f"{out.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench(robot: str, surface: str) -> dict:
    """One row (see the module docstring): cold and warm builds in fresh processes."""
    with tempfile.TemporaryDirectory() as cache:
        cold = _probe(robot, surface, cache)
        warm = _probe(robot, surface, cache)
    model = RobotModel.from_urdf(robot_path(robot), surface=surface)
    names = [f"buried-v{HYGIENE_VERSIONS[-1]}-{surface_hash(b.triangles)}.npy"
             for b in model.bodies if b.n_faces]
    return {"robot": robot, "surface": surface, "faces": cold["faces"],
            "cold_s": cold["build_s"], "warm_s": warm["build_s"],
            "first_ms": warm["first_ms"], "second_ms": warm["second_ms"],
            "prebuilt": all((prebuilt_dir() / n).is_file() for n in names)}


def write_prebuilt(robots: tuple[str, ...] = ROBOTS,
                   surfaces: tuple[str, ...] = ("collision", "visual")) -> list[Path]:
    """Compute (or take from the cache) the hygiene masks of every version for the shipped
    ``robots``' ``surfaces`` and write them into the prebuilt directory; returns the files."""
    out = []
    d = prebuilt_dir()
    d.mkdir(parents=True, exist_ok=True)
    for robot in robots:
        for surface in surfaces:
            model = RobotModel.from_urdf(robot_path(robot), surface=surface)
            for body in model.bodies:
                if not body.n_faces:
                    continue
                for v in HYGIENE_VERSIONS:
                    path = d / f"buried-v{v}-{surface_hash(body.triangles)}.npy"
                    if not path.is_file():
                        mask = cached_buried(body.triangles, body.normals, version=v)
                        np.save(path, mask)
                    out.append(path)
    return sorted(set(out))
