"""Surface hygiene: find faces buried inside another part of the same body (docs/DESIGN.md §3.11).

Visual meshes are often several overlapping shells (Panda link6: ~23 % of its area lies
inside another shell). A buried face can never be touched, yet a force line through the body
fits it exactly. A face is buried when a point just outside it (centroid + ε·normal) lies
inside a connected component other than its own; inside-ness is the generalized
winding number with respect to that component, which tolerates the holes of real meshes.

The mask depends only on the triangles, so it is cached on disk next to the trees.
"""

from __future__ import annotations

import os

import numpy as np
from numba import njit

from touchloc.localize.hierarchy import cache_dir, surface_hash

VERSION = 3


def merged_faces(triangles: np.ndarray, digits: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """Shared vertices (V, 3) and faces (F, 3) of triangle soup (F, 3, 3), merged at
    ``digits`` decimals (Panda's OBJs carry V ≈ 3F unmerged vertices)."""
    P = triangles.reshape(-1, 3)
    key = np.round(P, digits)
    V, inv = np.unique(key, axis=0, return_inverse=True)
    return V, inv.reshape(-1, 3).astype(np.int64)


def components(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Component label (F,) of each face (edge-connected) and closedness (C,) per component:
    closed when every edge of it is shared by exactly two of its faces."""
    F = len(faces)
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(F), 3)
    _, einv, ecount = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    einv = einv.ravel()
    # union-find over faces sharing an edge
    order = np.argsort(einv, kind="stable")
    se, so = einv[order], owner[order]
    same = se[1:] == se[:-1]
    pairs = np.column_stack([so[:-1][same], so[1:][same]])
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(F, F))
    n, label = connected_components(g, directed=False)
    edge_ok = ecount[einv] == 2  # per (face, edge)
    face_ok = edge_ok.reshape(3, F).all(axis=0)
    closed = np.ones(n, dtype=bool)
    np.logical_and.at(closed, label, face_ok)
    return label, closed


@njit(cache=True)
def _winding(points, skip, tris, lo, hi, out):
    """Winding numbers (P,) of ``points`` (P, 3) w.r.t. triangles (K, 3, 3) (solid angle sum
    / 4π, Van Oosterom–Strackee); points flagged in ``skip`` or outside box [lo, hi] get 0."""
    for k in range(points.shape[0]):
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        out[k] = 0.0
        if skip[k] or px < lo[0] or py < lo[1] or pz < lo[2] or px > hi[0] or py > hi[1] \
                or pz > hi[2]:
            continue
        s = 0.0
        for f in range(tris.shape[0]):
            ax, ay, az = tris[f, 0, 0] - px, tris[f, 0, 1] - py, tris[f, 0, 2] - pz
            bx, by, bz = tris[f, 1, 0] - px, tris[f, 1, 1] - py, tris[f, 1, 2] - pz
            cx, cy, cz = tris[f, 2, 0] - px, tris[f, 2, 1] - py, tris[f, 2, 2] - pz
            la = np.sqrt(ax * ax + ay * ay + az * az)
            lb = np.sqrt(bx * bx + by * by + bz * bz)
            lc = np.sqrt(cx * cx + cy * cy + cz * cz)
            num = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
            den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
                   + (ax * cx + ay * cy + az * cz) * lb + (bx * cx + by * cy + bz * cz) * la)
            s += 2.0 * np.arctan2(num, den)
        out[k] = s / (4.0 * np.pi)


def buried_faces(triangles: np.ndarray, normals: np.ndarray, eps: float = 1e-3,
                 min_faces: int = 8) -> np.ndarray:
    """Boolean mask (F,) of faces buried inside another part of the same surface.

    triangles (F, 3, 3) m, normals (F, 3) outward unit. A face is buried when the point
    ``eps`` (m) outside its centroid has generalized winding number > 1/2 with respect to
    some edge-connected component other than its own (components of < ``min_faces`` faces
    enclose nothing worth testing). The winding number is robust to the small holes that
    visual meshes have (Panda link6: 41 shells, none closed), where ray parity is not.
    """
    F = len(triangles)
    if F == 0:
        return np.zeros(0, dtype=bool)
    _, faces = merged_faces(triangles)
    label, _ = components(faces)
    p = triangles.mean(axis=1) + eps * normals
    buried = np.zeros(F, dtype=bool)
    w = np.zeros(F)
    counts = np.bincount(label)
    if len(counts) < 2:
        return buried
    for c in np.flatnonzero(counts >= min_faces):
        sel = label == c
        T = np.ascontiguousarray(triangles[sel])
        V = T.reshape(-1, 3)
        _winding(p, sel | buried, T, V.min(axis=0), V.max(axis=0), w)
        buried |= w > 0.5
    return buried


def cached_buried(triangles: np.ndarray, normals: np.ndarray, use_cache: bool = True):
    """:func:`buried_faces` through the disk cache (keyed by the surface hash)."""
    path = cache_dir() / f"buried-v{VERSION}-{surface_hash(triangles)}.npy"
    if use_cache and path.is_file():
        try:
            mask = np.load(path)
            if mask.shape == (len(triangles),):
                return mask
        except Exception:  # torn cache file: recompute
            pass
    mask = buried_faces(triangles, normals)
    if use_cache:
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
        np.save(tmp, mask)
        os.replace(tmp, path)
    return mask
