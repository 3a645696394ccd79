"""Surface hierarchy per body: a tree of face clusters whose cones bound every contact wrench.

Each node covers a contiguous range of faces (in the tree's face order ``perm``) and carries
the generators of a cone containing every wrench a single contact on any of its faces can
produce: the 8 corners of a box around its vertices (principal axes of the cluster) times the
edges of one polyhedral cone containing every face's linearized friction cone (docs/DESIGN.md §3.6).
The NNLS residual of a node is then a certified lower bound of the residual of every face
below it. Nodes split by normals (2-means) while the normals spread more than
``split_angle``, else by position at the median along the principal axis: position-only
splits leave nodes whose cones are the whole force space and nothing prunes.

Trees depend only on the triangles and the contact model, so they are built once and cached
on disk (``$TOUCHLOC_CACHE`` or ``~/.cache/touchloc``), keyed by a hash of both.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from touchloc.localize.contact import ContactModel, cone_directions, tangent_basis

VERSION = 3
NODE_DIRS = 6  # edges of a node's cone: 6 bound as tightly as 8 here (same solves, -12 % time)
WHOLE_SPACE_DEG = 80.0  # a node cone wider than this is replaced by all of R³
_AXES6 = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])


@dataclass
class Tree:
    """A body's face hierarchy, arrays only (N nodes, F faces).

    perm (F,) body face index at each tree position; start/end (N,) face range [start, end)
    in tree order; child (N, 2) children (-1 for leaves); depth (N,); corners (N, 8, 3) box
    corners (body frame, m); dirs (N, NODE_DIRS, 3) cone edges (unit inward force
    directions); ndir (N,) edges in use (6 means the whole space ±axes).
    """

    perm: np.ndarray
    start: np.ndarray
    end: np.ndarray
    child: np.ndarray
    depth: np.ndarray
    corners: np.ndarray
    dirs: np.ndarray
    ndir: np.ndarray

    @property
    def n_nodes(self) -> int:
        return int(self.start.shape[0])

    def faces(self, node: int) -> np.ndarray:
        """Body face indices (k,) under ``node``."""
        return self.perm[self.start[node] : self.end[node]]


def cache_dir() -> Path:
    """Directory of the on-disk caches (created on demand)."""
    d = Path(os.environ.get("TOUCHLOC_CACHE", Path.home() / ".cache" / "touchloc"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def surface_hash(triangles: np.ndarray) -> str:
    """Content hash (hex) of a surface's triangles (F, 3, 3): the cache key of its trees."""
    T = np.ascontiguousarray(triangles, dtype=np.float64)
    h = hashlib.sha256()
    h.update(str(T.shape).encode())
    h.update(T.tobytes())
    return h.hexdigest()[:32]


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _two_means(n: np.ndarray, iters: int = 8) -> np.ndarray:
    """Boolean split (k,) of unit normals ``n`` (k, 3) into two clusters by direction."""
    mean = _unit(n.mean(axis=0))
    a = n[np.argmin(n @ mean)] if np.linalg.norm(n.mean(axis=0)) > 1e-9 else n[0]
    b = n[np.argmin(n @ a)]
    side = (n @ a) < (n @ b)
    for _ in range(iters):
        if side.all() or not side.any():
            break
        ca, cb = _unit(n[~side].sum(axis=0)), _unit(n[side].sum(axis=0))
        new = (n @ ca) < (n @ cb)
        if np.array_equal(new, side):
            break
        side = new
    return side


def _position_split(c: np.ndarray) -> np.ndarray:
    """Boolean split (k,) of centroids ``c`` (k, 3) at the median of the principal axis."""
    d = c - c.mean(axis=0)
    ext = d.max(axis=0) - d.min(axis=0)
    if len(c) > 64:
        axis = np.eye(3)[np.argmax(ext)]
    else:
        _, _, Vt = np.linalg.svd(d, full_matrices=False)
        axis = Vt[0]
    s = d @ axis
    k = len(c) // 2
    side = np.zeros(len(c), dtype=bool)
    side[np.argpartition(s, k)[k:]] = True
    return side


def _box_corners(V: np.ndarray) -> np.ndarray:
    """Corners (8, 3) of a box containing points ``V`` (k, 3), aligned with their principal
    axes (tighter than axis-aligned for slender clusters)."""
    c = V.mean(axis=0)
    d = V - c
    if len(V) >= 3:
        _, _, R = np.linalg.svd(d, full_matrices=False)
        if R.shape[0] < 3:
            R = np.eye(3)
    else:
        R = np.eye(3)
    s = d @ R.T
    lo, hi = s.min(axis=0), s.max(axis=0)
    # a hair of slack so corners of a flat cluster still contain its points after rounding
    pad = 1e-9 * max(float(np.abs(V).max()), 1.0)
    lo, hi = lo - pad, hi + pad
    sel = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=bool)
    local = np.where(sel, hi, lo)
    return c + local @ R


def _node_cone(normals: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, int]:
    """Edges (NODE_DIRS, 3) and count of a polyhedral cone containing every direction in
    ``dirs`` (k, m, 3); ``normals`` (k, 3) outward face normals give its axis."""
    D = _unit(dirs.reshape(-1, 3))
    a = -normals.mean(axis=0)
    out = np.zeros((NODE_DIRS, 3))
    if np.linalg.norm(a) < 1e-6:
        out[:6] = _AXES6
        return out, 6
    a = _unit(a)
    cmin = float(np.clip((D @ a).min(), -1.0, 1.0))
    theta = np.arccos(cmin)
    # circumscribe the circular cone of half-angle theta (plus rounding slack)
    theta = theta + 1e-9
    if np.degrees(theta) >= WHOLE_SPACE_DEG:
        out[:6] = _AXES6
        return out, 6
    t1, t2 = tangent_basis(a[None, :])
    ang = 2.0 * np.pi * np.arange(NODE_DIRS) / NODE_DIRS
    rad = np.tan(theta) / np.cos(np.pi / NODE_DIRS)
    e = a + rad * (np.cos(ang)[:, None] * t1 + np.sin(ang)[:, None] * t2)
    return _unit(e), NODE_DIRS


def build_tree(
    triangles: np.ndarray,
    normals: np.ndarray,
    model: ContactModel,
    leaf_size: int = 4,
    split_angle: float = 35.0,
) -> Tree:
    """Build the hierarchy of triangles (F, 3, 3) m with outward unit normals (F, 3).

    Leaves hold ≤ ``leaf_size`` faces; the root is node 0.
    """
    F = int(triangles.shape[0])
    if F == 0:
        raise ValueError("cannot build a hierarchy over zero faces")
    if not np.isfinite(triangles).all() or not np.isfinite(normals).all():
        raise ValueError("triangles and normals must be finite (drop bad faces first)")
    dirs_f = cone_directions(normals, model)  # (F, m, 3)
    cen = triangles.mean(axis=1)
    perm = np.arange(F)
    cos_split = np.cos(np.radians(split_angle))
    start, end, depth, child = [0], [F], [0], [[-1, -1]]
    stack = [0]
    while stack:
        i = stack.pop()
        s, e = start[i], end[i]
        if e - s <= leaf_size:
            continue
        idx = perm[s:e]
        n = normals[idx]
        mean = n.mean(axis=0)
        spread = np.linalg.norm(mean) < 1e-9 or (n @ _unit(mean)).min() < cos_split
        side = _two_means(n) if spread else None
        if side is None or side.all() or not side.any():
            side = _position_split(cen[idx])
        perm[s:e] = np.concatenate([idx[~side], idx[side]])
        mid = s + int((~side).sum())
        kids = []
        for a, b in ((s, mid), (mid, e)):
            start.append(a)
            end.append(b)
            depth.append(depth[i] + 1)
            child.append([-1, -1])
            kids.append(len(start) - 1)
        child[i] = kids
        stack.extend(kids)
    N = len(start)
    corners = np.zeros((N, 8, 3))
    dirs = np.zeros((N, NODE_DIRS, 3))
    ndir = np.zeros(N, dtype=np.int64)
    for i in range(N):
        idx = perm[start[i] : end[i]]
        corners[i] = _box_corners(triangles[idx].reshape(-1, 3))
        dirs[i], ndir[i] = _node_cone(normals[idx], dirs_f[idx])
    return Tree(
        perm=perm,
        start=np.asarray(start, dtype=np.int64),
        end=np.asarray(end, dtype=np.int64),
        child=np.asarray(child, dtype=np.int64).reshape(N, 2),
        depth=np.asarray(depth, dtype=np.int64),
        corners=corners,
        dirs=dirs,
        ndir=ndir,
    )


def tree_key(triangles: np.ndarray, model: ContactModel, leaf_size: int, split_angle: float):
    """Cache key (str) of a tree: surface hash + contact-model and build parameters."""
    params = f"v{VERSION}-{NODE_DIRS}-{model.kind}-{model.mu:.6g}-{model.edges}-{model.torsion:.6g}"
    params += f"-{leaf_size}-{split_angle:.3g}"
    return f"tree-{surface_hash(triangles)}-{hashlib.sha256(params.encode()).hexdigest()[:12]}"


def cached_tree(
    triangles: np.ndarray,
    normals: np.ndarray,
    model: ContactModel,
    leaf_size: int = 4,
    split_angle: float = 35.0,
    use_cache: bool = True,
) -> Tree:
    """:func:`build_tree`, loaded from / saved to the disk cache when ``use_cache``."""
    path = cache_dir() / (tree_key(triangles, model, leaf_size, split_angle) + ".npz")
    if use_cache and path.is_file():
        try:
            with np.load(path) as z:
                return Tree(**{k: z[k] for k in Tree.__dataclass_fields__})
        except Exception:  # a torn or stale cache file: rebuild it
            pass
    tree = build_tree(triangles, normals, model, leaf_size, split_angle)
    if use_cache:
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, **tree.__dict__)
        os.replace(tmp, path)
    return tree
