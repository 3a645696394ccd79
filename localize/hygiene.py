"""Surface hygiene: find the faces buried inside the solid of their own body (docs/DESIGN.md
§3.11).

A buried face can never be touched, yet a force line through the body fits it exactly. Real
meshes bury faces in several ways: visual meshes are overlapping shells (Panda link6: 41 of
them, none closed), collision meshes are closed shells that interpenetrate (pybullet_data's
Panda link7 and hand) or triangle soup of open pieces that overlap (its link6: 34 pieces).

- The **solid** of a body is the union of its pieces' solids: a point is inside when the
  generalized winding number of some edge-connected piece of the body's surface (any link of
  the rigid body, the face's own piece included) exceeds 1/2 there. A piece with holes counts
  as closed by caps across them: outside that capped piece its winding number stays below 1/2.
  The winding number of the whole surface is not used: where open pieces overlap, their
  windings add up to anything in (-1, 1) outside the body (pybullet_data's Panda link6: up to
  0.7 at 1 mm outside), while each piece's own stays below 1/2 outside it. Closed shells
  wound inside-out are turned outward first: a sealed cavity can no more be reached than the
  material around it.
- A face is **buried** when the solid lies on both of its sides: the points ``eps`` off the
  face along +normal and -normal are both inside, at its centroid and at every point of a grid
  over it (corners and edges included, about ``spacing`` apart). A face partly inside another
  part keeps its exposed part searchable; testing both sides makes the test independent of
  which way the face itself is wound.

Other bodies of the robot do not count: they move, and a face covered by a neighbour at one
configuration is exposed at another, while the mask serves every configuration.

Winding numbers come from a tree per piece (Barill et al., SIGGRAPH 2018: clusters farther
than ``BETA`` times their radius are summed as dipoles, nearer ones exactly); outside a piece's
bounding box its winding number is below 1/2, so the piece is skipped there. The mask depends
only on the triangles, so it is cached on disk next to the trees.
"""

from __future__ import annotations

import os

import numpy as np
from numba import njit

from touchloc.localize.hierarchy import cache_dir, prebuilt_dir, surface_hash

VERSION = 4
BETA = 3.0  # far-field clusters: farther than BETA radii from the point (error ~1e-2)
LEAF = 8  # triangles per leaf of the winding trees
# grid points on a face's corners and edges are pulled this far towards its centroid: off a
# neighbour that meets the face at a right angle
INSET = 1e-3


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


def outward_shells(triangles: np.ndarray, label: np.ndarray, closed: np.ndarray) -> np.ndarray:
    """Triangles (F, 3, 3) with every closed shell (``label`` (F,) and ``closed`` (C,) of
    :func:`components`) wound outward: positive enclosed volume. Open pieces stay as they are
    (their winding is the only orientation they have)."""
    T = triangles
    vol = np.einsum("ij,ij->i", T[:, 0], np.cross(T[:, 1], T[:, 2])) / 6.0
    flip = closed & (np.bincount(label, weights=vol, minlength=len(closed)) < 0.0)
    if not flip.any():
        return T
    T = T.copy()
    f = flip[label]
    T[f] = T[f][:, [0, 2, 1]]
    return T


@njit(cache=True)
def _solid_angles(px, py, pz, tris, a, b):
    """Sum of the signed solid angles (sr) of triangles ``tris[a:b]`` seen from (px, py, pz)
    (Van Oosterom–Strackee; positive behind a counter-clockwise face)."""
    s = 0.0
    for f in range(a, b):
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
    return s


@njit(cache=True)
def _tree_winding(px, py, pz, root, tris, start, end, child, center, radius, dipole):
    """Winding number at (px, py, pz) of the triangles under node ``root``: nodes farther
    than ``BETA`` radii as dipoles, leaves near the point exactly."""
    stack = np.empty(128, np.int64)
    stack[0] = root
    top = 1
    s = 0.0
    while top > 0:
        top -= 1
        k = stack[top]
        dx, dy, dz = center[k, 0] - px, center[k, 1] - py, center[k, 2] - pz
        r2 = dx * dx + dy * dy + dz * dz
        if r2 > (BETA * radius[k]) ** 2:
            s += (dipole[k, 0] * dx + dipole[k, 1] * dy + dipole[k, 2] * dz) / (r2 * np.sqrt(r2))
        elif child[k, 0] < 0:
            s += _solid_angles(px, py, pz, tris, start[k], end[k])
        else:
            stack[top] = child[k, 0]
            stack[top + 1] = child[k, 1]
            top += 2
    return s / (4.0 * np.pi)


@njit(cache=True)
def _inside(px, py, pz, roots, lo, hi, tris, start, end, child, center, radius, dipole):
    """Is (px, py, pz) inside some piece: winding number above 1/2 (pieces whose bounding
    box does not hold the point are skipped: below 1/2 there)?"""
    for c in range(roots.shape[0]):
        if px < lo[c, 0] or py < lo[c, 1] or pz < lo[c, 2] or px > hi[c, 0] \
                or py > hi[c, 1] or pz > hi[c, 2]:
            continue
        if _tree_winding(px, py, pz, roots[c], tris, start, end, child, center, radius,
                         dipole) > 0.5:
            return True
    return False


@njit(cache=True)
def _inside_many(P, roots, lo, hi, tris, start, end, child, center, radius, dipole):
    out = np.empty(P.shape[0], np.bool_)
    for i in range(P.shape[0]):
        out[i] = _inside(P[i, 0], P[i, 1], P[i, 2], roots, lo, hi, tris, start, end, child,
                         center, radius, dipole)
    return out


def _subtree(T: np.ndarray, leaf: int) -> tuple[np.ndarray, ...]:
    """Median-split tree over triangles ``T`` (K, 3, 3): the triangles' order (K,) and, per
    node, start/end (range in that order), child (2,), area-weighted centre (3,), radius of
    a sphere about it holding its vertices, and dipole Σ area·normal (3,)."""
    cen = T.mean(axis=1)
    order = np.arange(len(T))
    start, end, child = [0], [len(T)], [[-1, -1]]
    todo = [0]
    while todo:
        k = todo.pop()
        a, b = start[k], end[k]
        if b - a <= leaf:
            continue
        idx = order[a:b]
        c = cen[idx]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        m = (b - a) // 2
        order[a:b] = idx[np.argpartition(c[:, axis], m)]
        child[k] = [len(start), len(start) + 1]
        start += [a, a + m]
        end += [a + m, b]
        child += [[-1, -1], [-1, -1]]
        todo += [len(start) - 2, len(start) - 1]
    S = T[order]
    s, e, child = np.array(start), np.array(end), np.array(child, np.int64)
    vec = 0.5 * np.cross(S[:, 1] - S[:, 0], S[:, 2] - S[:, 0])
    area = np.linalg.norm(vec, axis=1)
    cs_a = np.concatenate([[0.0], np.cumsum(area)])
    cs_c = np.vstack([np.zeros((1, 3)), np.cumsum(area[:, None] * S.mean(axis=1), axis=0)])
    cs_v = np.vstack([np.zeros((1, 3)), np.cumsum(vec, axis=0)])
    node_area = cs_a[e] - cs_a[s]
    center = (cs_c[e] - cs_c[s]) / np.where(node_area > 0, node_area, 1.0)[:, None]
    radius = np.zeros(len(s))
    for k in range(len(s) - 1, -1, -1):  # children come after their parent
        if child[k, 0] < 0:
            d = S[s[k]:e[k]].reshape(-1, 3) - center[k]
            radius[k] = np.sqrt((d * d).sum(axis=1).max())
        else:
            radius[k] = max(np.linalg.norm(center[c] - center[k]) + radius[c] for c in child[k])
    return order, s, e, child, center, radius, cs_v[e] - cs_v[s]


class PieceTrees:
    """Winding-number trees of each edge-connected piece of a surface (F, 3, 3) m, closed
    shells wound outward (:func:`outward_shells`): :meth:`inside` tests points against the
    union of the pieces' solids."""

    def __init__(self, triangles: np.ndarray, leaf: int = LEAF):
        T = np.ascontiguousarray(triangles, dtype=float)
        _, faces = merged_faces(T)
        label, closed = components(faces)
        T = outward_shells(T, label, closed)
        parts = [_subtree(T[label == c], leaf) for c in range(len(closed))]
        tris, roots, lo, hi, arrays = [], [], [], [], [[] for _ in range(6)]
        n_tri = n_node = 0
        for c, (order, s, e, child, center, radius, dipole) in enumerate(parts):
            Tc = T[label == c][order]
            tris.append(Tc)
            roots.append(n_node)
            lo.append(Tc.reshape(-1, 3).min(axis=0))
            hi.append(Tc.reshape(-1, 3).max(axis=0))
            for out, a in zip(arrays, (s + n_tri, e + n_tri, np.where(child >= 0, child + n_node,
                                                                         -1),
                                       center, radius, dipole)):
                out.append(a)
            n_tri += len(Tc)
            n_node += len(s)
        self.roots = np.array(roots, np.int64)
        self.lo, self.hi = np.array(lo), np.array(hi)
        self.tris = np.ascontiguousarray(np.concatenate(tris))
        (self.start, self.end, self.child, self.center, self.radius,
         self.dipole) = (np.ascontiguousarray(np.concatenate(a)) for a in arrays)

    def arrays(self) -> tuple[np.ndarray, ...]:
        """What the compiled tests take: roots, lo, hi, tris and the node arrays."""
        return (self.roots, self.lo, self.hi, self.tris, self.start, self.end, self.child,
                self.center, self.radius, self.dipole)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Boolean (P,): is each of ``points`` (P, 3) m inside the solid of some piece?"""
        P = np.ascontiguousarray(points, dtype=float).reshape(-1, 3)
        return _inside_many(P, *self.arrays())


@njit(cache=True)
def _face_buried(f, h, T, N, eps, roots, lo, hi, tris, start, end, child, center, radius,
                 dipole):
    """Is the solid on both sides of face ``f`` at every point of a grid over it, no two
    neighbours farther apart than about ``h`` (m)? Rows run parallel to the face's shortest
    edge, from the opposite corner; corners and edges are included, pulled in by ``INSET``
    of the way to the centroid."""
    e = np.empty(3)
    for k in range(3):
        d = T[f, (k + 2) % 3] - T[f, (k + 1) % 3]
        e[k] = np.sqrt((d * d).sum())  # edge opposite corner k
    k = np.argmin(e)
    A, B, C = T[f, k], T[f, (k + 1) % 3], T[f, (k + 2) % 3]
    c = (A + B + C) / 3.0
    rows = max(1, int(np.ceil(max(e[(k + 1) % 3], e[(k + 2) % 3]) / h)))
    for i in range(rows + 1):
        s = i / rows
        cols = max(1, int(np.ceil(s * e[k] / h)))
        for j in range(cols + 1):
            p = A + s * ((B - A) + (j / cols) * (C - B))
            p = p + INSET * (c - p)
            for sgn in (1.0, -1.0):
                q = p + sgn * eps * N[f]
                if not _inside(q[0], q[1], q[2], roots, lo, hi, tris, start, end, child,
                               center, radius, dipole):
                    return False
    return True


@njit(cache=True)
def _buried_on_grid(faces, h, T, N, eps, roots, lo, hi, tris, start, end, child, center,
                    radius, dipole):
    """:func:`_face_buried` for each face (K,) of ``faces``."""
    out = np.empty(faces.shape[0], np.bool_)
    for i in range(faces.shape[0]):
        out[i] = _face_buried(faces[i], h, T, N, eps, roots, lo, hi, tris, start, end, child,
                              center, radius, dipole)
    return out


def buried_faces(triangles: np.ndarray, normals: np.ndarray, eps: float = 1e-3,
                 spacing: float = 2e-3) -> np.ndarray:
    """Boolean mask (F,) of faces buried inside the solid of their surface.

    triangles (F, 3, 3) m, normals (F, 3) unit, of one rigid body. A face is buried when the
    points ``eps`` (m) off it on both sides are inside the solid (:class:`PieceTrees`): at its
    centroid and, for a face longer than ``spacing`` (m), at every point of a grid over it
    (corners and edges included) with about ``spacing`` between neighbours. One point outside
    keeps the face.
    """
    F = len(triangles)
    if F == 0:
        return np.zeros(0, dtype=bool)
    T = np.ascontiguousarray(triangles, dtype=float)
    N = np.ascontiguousarray(normals, dtype=float)
    trees = PieceTrees(T)
    c = T.mean(axis=1)
    buried = trees.inside(c + eps * N)
    buried[buried] = trees.inside(c[buried] - eps * N[buried])
    edge = np.linalg.norm(T - T[:, [1, 2, 0]], axis=2).max(axis=1)
    grid = np.flatnonzero(buried & (edge > spacing))
    if len(grid):
        buried[grid] = _buried_on_grid(grid, float(spacing), T, N, float(eps), *trees.arrays())
    return buried


# ---- hygiene version 3 ----------------------------------------------------------------------


@njit(cache=True)
def _winding_v3(points, skip, tris, lo, hi, out):
    """Winding numbers (P,) of ``points`` (P, 3) w.r.t. triangles (K, 3, 3) (solid angle sum
    / 4π, Van Oosterom–Strackee); points flagged in ``skip`` or outside box [lo, hi] get 0."""
    for k in range(points.shape[0]):
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        out[k] = 0.0
        if skip[k] or px < lo[0] or py < lo[1] or pz < lo[2] or px > hi[0] or py > hi[1] \
                or pz > hi[2]:
            continue
        out[k] = _solid_angles(px, py, pz, tris, 0, tris.shape[0]) / (4.0 * np.pi)


def buried_faces_v3(triangles: np.ndarray, normals: np.ndarray, eps: float = 1e-3,
                 min_faces: int = 8) -> np.ndarray:
    """Hygiene version 3, kept bit for bit (the recovery envs released with it use its masks):
    boolean mask (F,) of faces buried inside another part of the same surface.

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
        _winding_v3(p, sel | buried, T, V.min(axis=0), V.max(axis=0), w)
        buried |= w > 0.5
    return buried


#: the hygiene versions a search can use: 4 (the default) and 3 (its predecessor)
VERSIONS = (3, 4)


def cached_buried(triangles: np.ndarray, normals: np.ndarray, use_cache: bool = True,
                  version: int = VERSION) -> np.ndarray:
    """:func:`buried_faces` (or, ``version`` 3, :func:`buried_faces_v3`) through the disk
    cache (keyed by the surface hash); shipped robots' masks are read from
    :func:`~touchloc.localize.hierarchy.prebuilt_dir` first."""
    if version not in VERSIONS:
        raise ValueError(f"hygiene version must be one of {VERSIONS}, got {version!r}")
    name = f"buried-v{version}-{surface_hash(triangles)}.npy"
    for path in (prebuilt_dir() / name, cache_dir() / name):
        if (use_cache or path.parent == prebuilt_dir()) and path.is_file():
            try:
                mask = np.load(path)
                if mask.shape == (len(triangles),):
                    return mask
            except Exception:  # torn cache file: recompute
                pass
    path = cache_dir() / name
    mask = (buried_faces if version == 4 else buried_faces_v3)(triangles, normals)
    if use_cache:
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
        np.save(tmp, mask)
        os.replace(tmp, path)
    return mask
