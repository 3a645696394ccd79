"""Link surfaces: the triangles a contact can touch, in link or body frames.

Loads the meshes (or primitives) a URDF gives a link, puts them in the link frame, merges
duplicated vertices and drops faces that cannot carry a contact (degenerate or non-finite),
counting what it dropped.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
import yourdfpy

SURFACES = ("collision", "visual")


@dataclass
class MeshReport:
    """What loading one link's surface found: counts, and problems tolerated."""

    link: str
    files: list[str] = field(default_factory=list)
    faces: int = 0
    dropped_degenerate: int = 0
    watertight: bool = True


def _primitive(geometry: yourdfpy.Geometry) -> trimesh.Trimesh | None:
    if geometry.box is not None:
        return trimesh.creation.box(extents=np.asarray(geometry.box.size, dtype=float))
    if geometry.cylinder is not None:
        c = geometry.cylinder
        return trimesh.creation.cylinder(radius=c.radius, height=c.length, sections=48)
    if geometry.sphere is not None:
        return trimesh.creation.icosphere(subdivisions=3, radius=geometry.sphere.radius)
    return None


def load_mesh_file(path: str | Path) -> trimesh.Trimesh:
    """One triangle mesh from ``path`` (scenes are concatenated), vertices merged, in file units.

    Raises ``FileNotFoundError`` when the file is missing and ``ValueError`` when it does not
    parse as a triangle mesh with at least one finite face.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mesh file not found: {path}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for malformed files
        raise ValueError(f"cannot read mesh {path}: {e}") from e
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"mesh {path} has no triangles")
    return trimesh.Trimesh(loaded.vertices, loaded.faces, process=True, validate=False)


def link_meshes(
    urdf: yourdfpy.URDF, link: str, surface: str = "collision"
) -> tuple[list[trimesh.Trimesh], list[str]]:
    """Meshes of ``link`` for ``surface`` ('collision' or 'visual'), in the link frame (m).

    Returns the meshes and the file names they came from ('<box>' etc. for primitives).
    """
    if surface not in SURFACES:
        raise ValueError(f"surface must be one of {SURFACES}, got {surface!r}")
    lk = urdf.link_map[link]
    elements = lk.collisions if surface == "collision" else lk.visuals
    meshes, names = [], []
    for el in elements:
        g = el.geometry
        if g is None:
            continue
        if g.mesh is not None:
            fname = urdf._filename_handler(fname=g.mesh.filename)
            m = load_mesh_file(fname)
            if g.mesh.scale is not None:
                s = np.broadcast_to(np.asarray(g.mesh.scale, dtype=float), (3,))
                m.apply_transform(np.diag([*s, 1.0]))
            names.append(str(fname))
        else:
            m = _primitive(g)
            if m is None:
                continue
            names.append("<primitive>")
        if el.origin is not None:
            m.apply_transform(np.asarray(el.origin, dtype=float))
        meshes.append(m)
    return meshes, names


def triangles(meshes: list[trimesh.Trimesh], report: MeshReport) -> np.ndarray:
    """Stacked triangles (F, 3, 3) in m, degenerate and non-finite faces removed and counted."""
    tris = [np.asarray(m.vertices, dtype=float)[np.asarray(m.faces)] for m in meshes]
    if not tris:
        return np.zeros((0, 3, 3))
    T = np.concatenate(tris)
    area2 = np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    scale = max(float(np.nanmax(np.abs(T))) if np.isfinite(T).any() else 1.0, 1e-9)
    ok = np.isfinite(T).all(axis=(1, 2)) & (area2 > 1e-12 * scale**2)
    report.dropped_degenerate += int((~ok).sum())
    report.faces += int(ok.sum())
    report.watertight &= all(m.is_watertight for m in meshes)
    return T[ok]


def face_normals(T: np.ndarray) -> np.ndarray:
    """Outward unit normals (F, 3) of triangles (F, 3, 3) wound counter-clockwise."""
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def transform_triangles(X: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Triangles (F, 3, 3) mapped by pose ``X`` (4, 4)."""
    return T @ X[:3, :3].T + X[:3, 3]


def edge_faces(T: np.ndarray, N: np.ndarray, step: float = np.radians(20.0),
               width: float = 5e-4, max_angle: float = np.radians(150.0),
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Thin faces on the sharp convex edges of triangles ``T`` (F, 3, 3) m with normals ``N``
    (F, 3): their normal fans, as features of their own.

    A contact on an edge can push along any normal between its two faces', and a face's
    friction cone only reaches ``atan(μ)`` past its own normal: a box corner hit square-on
    fits no face. Each convex edge whose faces' normals differ by more than ``step`` rad gets
    strips ``width`` m wide in its supporting planes, at normals evenly spaced (at most
    ``step`` apart) strictly between the two. Knife edges (normals more than ``max_angle``
    apart, a wedge's apex) are left out: a fan of nearly 180° fits almost any force at one
    point, and would explain contacts anywhere near it. Returns the strips' triangles
    (E, 3, 3), unit normals (E, 3), and the index (E,) of the face each came from.
    """
    from touchloc.localize.hygiene import merged_faces

    empty = (np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0, np.int64))
    if len(T) < 2:
        return empty
    V, F = merged_faces(np.asarray(T, float))
    mesh = trimesh.Trimesh(V, F, process=False, validate=False)
    adj, edges = mesh.face_adjacency, mesh.face_adjacency_edges
    if len(adj) == 0:
        return empty
    n1, n2 = N[adj[:, 0]], N[adj[:, 1]]
    angle = np.arccos(np.clip((n1 * n2).sum(axis=1), -1.0, 1.0))
    # convex: the second face's far vertex lies below the first face's plane
    far = mesh.face_adjacency_unshared[:, 1]
    convex = ((V[far] - V[edges[:, 0]]) * n1).sum(axis=1) < 0.0
    sel = np.flatnonzero(convex & (angle > step) & (angle <= max_angle))
    tris, nrms, src = [], [], []
    for i in sel:
        a, b = V[edges[i, 0]], V[edges[i, 1]]
        e = (b - a) / np.linalg.norm(b - a)
        k = int(np.ceil(angle[i] / step)) - 1
        for s in np.arange(1, k + 1) / (k + 1):
            # slerp between the two normals
            th = angle[i]
            n = (np.sin((1 - s) * th) * n1[i] + np.sin(s * th) * n2[i]) / np.sin(th)
            n /= np.linalg.norm(n)
            # (b - a) × (n × e) is along +n (n ⊥ e): this winding points the strip outward
            d = np.cross(n, e) * width
            tris.append(np.array([[a, b, b + d], [a, b + d, a + d]]))
            nrms.extend([n, n])
            src.extend([adj[i, 0]] * 2)
    if not tris:
        return empty
    return np.concatenate(tris), np.array(nrms), np.array(src, np.int64)
