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
from numba import njit

from touchloc.localize.contact import ContactModel, cone_directions, tangent_basis
from touchloc.meshes import mesh_root

VERSION = 4
NODE_DIRS = 6  # edges of a node's cone: 6 bound as tightly as 8 here (same solves, -12 % time)
WHOLE_SPACE_DEG = 80.0  # a node cone wider than this is replaced by all of R³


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


def prebuilt_dir() -> Path:
    """Directory of the search data shipped for the shipped robots' surfaces (files named as
    in :func:`cache_dir`), read before the cache: a fresh install indexes them in seconds."""
    return mesh_root() / "prebuilt"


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


@njit(cache=True)
def _mean_rows(X, idx, n):
    # mean (3,) of rows X[idx[:n]]
    m = np.zeros(3)
    for i in range(n):
        for a in range(3):
            m[a] += X[idx[i], a]
    for a in range(3):
        m[a] /= n
    return m


@njit(cache=True)
def _dot(X, i, v):
    # X[i] · v for a row of X (k, 3) and v (3,)
    return X[i, 0] * v[0] + X[i, 1] * v[1] + X[i, 2] * v[2]


@njit(cache=True)
def _unit3(v):
    s = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return v / s if s > 0 else v


@njit(cache=True)
def _two_means(N, idx, n, side, iters):
    """Split (side (n,) bool) of the unit normals N[idx[:n]] into two clusters by direction:
    seeded by the normal farthest from the mean and the one farthest from that, then a few
    rounds of 2-means on the sphere."""
    mean = _mean_rows(N, idx, n)
    if np.sqrt(mean @ mean) > 1e-9:
        mu = _unit3(mean)
        ia, best = 0, np.inf
        for i in range(n):
            d = _dot(N, idx[i], mu)
            if d < best:
                best, ia = d, i
    else:
        ia = 0
    a = N[idx[ia]].copy()
    ib, best = 0, np.inf
    for i in range(n):
        d = _dot(N, idx[i], a)
        if d < best:
            best, ib = d, i
    b = N[idx[ib]].copy()
    for i in range(n):
        side[i] = _dot(N, idx[i], a) < _dot(N, idx[i], b)
    for _ in range(iters):
        na = 0
        for i in range(n):
            na += side[i]
        if na == 0 or na == n:
            break
        ca = np.zeros(3)
        cb = np.zeros(3)
        for i in range(n):
            acc = cb if side[i] else ca
            for k in range(3):
                acc[k] += N[idx[i], k]
        ca = _unit3(ca)
        cb = _unit3(cb)
        changed = False
        for i in range(n):
            new = _dot(N, idx[i], ca) < _dot(N, idx[i], cb)
            if new != side[i]:
                changed = True
            side[i] = new
        if not changed:
            break


@njit(cache=True)
def _principal_axes(P, idx, n, rows):
    """Principal axes R (3, 3) (rows, by decreasing spread) of the points P[idx[:n]] when
    ``rows`` is 1, or of the triangles' vertices P (F, 3, 3) of faces idx[:n] when 3; and
    their mean (3,)."""
    c = np.zeros(3)
    cnt = 0
    for i in range(n):
        for v in range(rows):
            for a in range(3):
                c[a] += P[idx[i], v, a]
            cnt += 1
    c /= cnt
    C = np.zeros((3, 3))
    for i in range(n):
        for v in range(rows):
            d0 = P[idx[i], v, 0] - c[0]
            d1 = P[idx[i], v, 1] - c[1]
            d2 = P[idx[i], v, 2] - c[2]
            C[0, 0] += d0 * d0
            C[0, 1] += d0 * d1
            C[0, 2] += d0 * d2
            C[1, 1] += d1 * d1
            C[1, 2] += d1 * d2
            C[2, 2] += d2 * d2
    C[1, 0], C[2, 0], C[2, 1] = C[0, 1], C[0, 2], C[1, 2]
    _, U = np.linalg.eigh(C)
    R = np.empty((3, 3))
    for k in range(3):
        for a in range(3):
            R[k, a] = U[a, 2 - k]
    return R, c


@njit(cache=True)
def _build(tri, nrm, cen, leaf_size, cos_split, perm, start, end, depth, child):
    """The tree's structure (node arrays filled, returns their count N): each node split in
    two by normals (2-means) while they spread more than ``cos_split``, else at the median of
    its centroids along their principal axis (the axis of largest extent on big nodes)."""
    F = tri.shape[0]
    side = np.zeros(F, dtype=np.bool_)
    tmp = np.empty(F, dtype=np.int64)
    key = np.empty(F)
    cen3 = cen.reshape(F, 1, 3)
    start[0] = 0
    end[0] = F
    depth[0] = 0
    child[0, 0] = -1
    child[0, 1] = -1
    N = 1
    stack = np.empty(2 * F + 2, dtype=np.int64)
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        i = stack[top]
        s, e = start[i], end[i]
        n = e - s
        if n <= leaf_size:
            continue
        idx = perm[s:e]
        mean = _mean_rows(nrm, idx, n)
        ml = np.sqrt(mean @ mean)
        spread = ml < 1e-9
        if not spread:
            mu = mean / ml
            for j in range(n):
                if _dot(nrm, idx[j], mu) < cos_split:
                    spread = True
                    break
        ok = False
        if spread:
            _two_means(nrm, idx, n, side, 8)
            na = 0
            for j in range(n):
                na += side[j]
            ok = 0 < na < n
        if not ok:
            if n > 64:
                lo = np.full(3, np.inf)
                hi = np.full(3, -np.inf)
                for j in range(n):
                    for a in range(3):
                        v = cen[idx[j], a]
                        lo[a] = min(lo[a], v)
                        hi[a] = max(hi[a], v)
                ax = np.zeros(3)
                ax[np.argmax(hi - lo)] = 1.0
            else:
                R, _ = _principal_axes(cen3, idx, n, 1)
                ax = R[0].copy()
            for j in range(n):
                key[j] = _dot(cen, idx[j], ax)
            order = np.argsort(key[:n], kind="mergesort")
            for j in range(n):
                side[j] = False
            for j in range(n // 2, n):
                side[order[j]] = True
        m = 0
        for j in range(n):
            if not side[j]:
                tmp[m] = idx[j]
                m += 1
        mid = s + m
        for j in range(n):
            if side[j]:
                tmp[m] = idx[j]
                m += 1
        for j in range(n):
            perm[s + j] = tmp[j]
        for c in range(2):
            start[N] = s if c == 0 else mid
            end[N] = mid if c == 0 else e
            depth[N] = depth[i] + 1
            child[N, 0] = -1
            child[N, 1] = -1
            child[i, c] = N
            stack[top] = N
            top += 1
            N += 1
    return N


@njit(cache=True)
def _geometry(tri, nrm, dirs_f, perm, start, end, n_dirs, whole_cos, corners, dirs, ndir):
    """Each node's box corners (principal axes of its vertices, padded by a hair so that a
    flat cluster's corners still contain its points after rounding) and cone edges (a
    circumscribed n_dirs-gon around the mean inward normal holding every face's cone edges,
    or the 6 ± axes when that cone is wider than ``whole_cos``)."""
    m = dirs_f.shape[1]
    dinv = np.empty((dirs_f.shape[0], m))
    for f in range(dirs_f.shape[0]):
        for q in range(m):
            d2 = dirs_f[f, q, 0] ** 2 + dirs_f[f, q, 1] ** 2 + dirs_f[f, q, 2] ** 2
            dinv[f, q] = 1.0 / np.sqrt(d2) if d2 > 0 else 0.0
    for i in range(start.shape[0]):
        s, e = start[i], end[i]
        idx = perm[s:e]
        n = e - s
        R, c = _principal_axes(tri, idx, n, 3)
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        vmax = 0.0
        for j in range(n):
            for v in range(3):
                for k in range(3):
                    d = 0.0
                    for a in range(3):
                        d += (tri[idx[j], v, a] - c[a]) * R[k, a]
                    lo[k] = min(lo[k], d)
                    hi[k] = max(hi[k], d)
                for a in range(3):
                    vmax = max(vmax, abs(tri[idx[j], v, a]))
        pad = 1e-9 * max(vmax, 1.0)
        for q in range(8):
            for a in range(3):
                x = c[a]
                for k in range(3):
                    bit = (q >> (2 - k)) & 1
                    x += (hi[k] + pad if bit else lo[k] - pad) * R[k, a]
                corners[i, q, a] = x
        mean = _mean_rows(nrm, idx, n)
        ax = -mean
        whole = np.sqrt(ax @ ax) < 1e-6
        cmin = 1.0
        if not whole:
            ax = _unit3(ax)
            for j in range(n):
                f = idx[j]
                for q in range(m):
                    d = (dirs_f[f, q, 0] * ax[0] + dirs_f[f, q, 1] * ax[1]
                         + dirs_f[f, q, 2] * ax[2]) * dinv[f, q]
                    cmin = min(cmin, d)
            theta = np.arccos(max(min(cmin, 1.0), -1.0)) + 1e-9
            whole = np.cos(theta) <= whole_cos
        if whole:
            for q in range(6):
                for a in range(3):
                    dirs[i, q, a] = 0.0
                dirs[i, q, q // 2] = 1.0 if q % 2 == 0 else -1.0
            ndir[i] = 6
            continue
        ref = np.array([1.0, 0.0, 0.0]) if abs(ax[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        t1 = _unit3(np.cross(ax, ref))
        t2 = np.cross(ax, t1)
        rad = np.tan(theta) / np.cos(np.pi / n_dirs)
        for q in range(n_dirs):
            ang = 2.0 * np.pi * q / n_dirs
            d = ax + rad * (np.cos(ang) * t1 + np.sin(ang) * t2)
            dirs[i, q] = _unit3(d)
        ndir[i] = n_dirs


def _check_surface(triangles: np.ndarray, normals: np.ndarray, leaf_size: int) -> int:
    """The face count of a surface a tree can be built over, or a ValueError naming why not."""
    F = int(triangles.shape[0])
    if F == 0:
        raise ValueError("cannot build a hierarchy over zero faces")
    if not np.isfinite(triangles).all() or not np.isfinite(normals).all():
        raise ValueError("triangles and normals must be finite (drop bad faces first)")
    if leaf_size < 1:
        raise ValueError(f"leaf_size must be >= 1, got {leaf_size}")
    return F


def build_tree(
    triangles: np.ndarray,
    normals: np.ndarray,
    model: ContactModel,
    leaf_size: int = 4,
    split_angle: float = 35.0,
) -> Tree:
    """Build the hierarchy of triangles (F, 3, 3) m with outward unit normals (F, 3).

    Leaves hold ≤ ``leaf_size`` faces; the root is node 0. Compiled: ~1 s per 100k faces.
    """
    F = _check_surface(triangles, normals, leaf_size)
    tri = np.ascontiguousarray(triangles, dtype=float)
    nrm = np.ascontiguousarray(normals, dtype=float)
    dirs_f = np.ascontiguousarray(cone_directions(nrm, model))  # (F, m, 3)
    cen = np.ascontiguousarray(tri.mean(axis=1))
    cap = 2 * F + 1
    perm = np.arange(F, dtype=np.int64)
    start = np.zeros(cap, dtype=np.int64)
    end = np.zeros(cap, dtype=np.int64)
    depth = np.zeros(cap, dtype=np.int64)
    child = np.zeros((cap, 2), dtype=np.int64)
    N = _build(tri, nrm, cen, int(leaf_size), float(np.cos(np.radians(split_angle))), perm,
               start, end, depth, child)
    start, end, depth, child = start[:N], end[:N], depth[:N], np.ascontiguousarray(child[:N])
    corners = np.zeros((N, 8, 3))
    dirs = np.zeros((N, NODE_DIRS, 3))
    ndir = np.zeros(N, dtype=np.int64)
    _geometry(tri, nrm, dirs_f, perm, start, end, NODE_DIRS,
              float(np.cos(np.radians(WHOLE_SPACE_DEG))), corners, dirs, ndir)
    return Tree(perm=perm, start=start, end=end, child=child, depth=depth, corners=corners,
                dirs=dirs, ndir=ndir)


# ---- tree version 3 ------------------------------------------------------------------------

_AXES6 = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])


def _two_means_v3(n: np.ndarray, iters: int = 8) -> np.ndarray:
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


def _position_split_v3(c: np.ndarray) -> np.ndarray:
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


def _box_corners_v3(V: np.ndarray) -> np.ndarray:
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


def _node_cone_v3(normals: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, int]:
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


def build_tree_v3(
    triangles: np.ndarray,
    normals: np.ndarray,
    model: ContactModel,
    leaf_size: int = 4,
    split_angle: float = 35.0,
) -> Tree:
    """:func:`build_tree` as tree version 3 built it (numpy, one node at a time, ~50×
    slower): kept bit for bit, since the trees order the search and so its regions and
    evidence, and the envs released with it must observe what they did."""
    F = _check_surface(triangles, normals, leaf_size)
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
        side = _two_means_v3(n) if spread else None
        if side is None or side.all() or not side.any():
            side = _position_split_v3(cen[idx])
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
        corners[i] = _box_corners_v3(triangles[idx].reshape(-1, 3))
        dirs[i], ndir[i] = _node_cone_v3(normals[idx], dirs_f[idx])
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


#: the tree versions a search can be built on: 4 (compiled, the default) and 3 (its
#: numpy predecessor); the trees differ only in how ties of the splits fall
TREE_VERSIONS = (3, 4)
_BUILDERS = {3: build_tree_v3, 4: build_tree}


def tree_key(triangles: np.ndarray, model: ContactModel, leaf_size: int, split_angle: float,
             version: int = VERSION) -> str:
    """Cache key (str) of a tree: surface hash + contact-model, build parameters and tree
    version."""
    params = f"v{version}-{NODE_DIRS}-{model.kind}-{model.mu:.6g}-{model.edges}-{model.torsion:.6g}"
    params += f"-{leaf_size}-{split_angle:.3g}"
    return f"tree-{surface_hash(triangles)}-{hashlib.sha256(params.encode()).hexdigest()[:12]}"


def cached_tree(
    triangles: np.ndarray,
    normals: np.ndarray,
    model: ContactModel,
    leaf_size: int = 4,
    split_angle: float = 35.0,
    use_cache: bool = True,
    version: int = VERSION,
) -> Tree:
    """The tree of ``version`` (:data:`TREE_VERSIONS`), loaded from / saved to the disk cache
    when ``use_cache``."""
    if version not in _BUILDERS:
        raise ValueError(f"tree version must be one of {TREE_VERSIONS}, got {version!r}")
    path = cache_dir() / (tree_key(triangles, model, leaf_size, split_angle, version) + ".npz")
    if use_cache and path.is_file():
        try:
            with np.load(path) as z:
                return Tree(**{k: z[k] for k in Tree.__dataclass_fields__})
        except Exception:  # a torn or stale cache file: rebuild it
            pass
    tree = _BUILDERS[version](triangles, normals, model, leaf_size, split_angle)
    if use_cache:
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, **tree.__dict__)
        os.replace(tmp, path)
    return tree
