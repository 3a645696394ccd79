"""Link meshes and URDFs shipped with touchloc.

``urdf_path(name)`` returns the path of a shipped robot's URDF; the names are
the keys of ``ROBOTS``.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

# name -> URDF path relative to this package
ROBOTS: dict[str, str] = {
    "planar": "planar/planar_arm.urdf",
    "curved": "curved/curved_arm.urdf",
    "panda": "panda/panda.urdf",
}


def mesh_root() -> Path:
    """Directory holding the shipped meshes and URDFs."""
    return Path(str(files(__name__)))


def urdf_path(name: str) -> Path:
    """Path of the shipped robot ``name`` ('planar', 'curved', 'panda')."""
    if name not in ROBOTS:
        raise ValueError(f"unknown robot {name!r}; shipped robots are {sorted(ROBOTS)}")
    path = mesh_root() / ROBOTS[name]
    if not path.is_file():
        raise FileNotFoundError(f"shipped URDF for {name!r} is missing: {path}")
    return path
