"""The fit problem of one query and the generator columns of its faces, nodes and points.

A :class:`Problem` bundles what every compiled fit reads: the bodies' reduced maps at q
(:func:`bodymaps.reduce_bodies`) and the searched faces (:class:`index.SearchIndex`). A face's
relaxed fit spreads forces over its three corners, a node's over its bounding box's corners
(docs/DESIGN.md §3.6); the columns of both are stored as rows for the NNLS kernel (:mod:`nnls`),
padded to 6 rows.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class Problem(NamedTuple):
    """One query's fit problem (nb bodies, F faces, n joints), read by every kernel.

    Mr (nb, 6, 6) whitened reduced maps (first ``rank[b]`` rows used), t (nb, 6) whitened
    reduced τ, perp2 (nb,) ||τ⊥||² off each map's row space, rank (nb,) int64, X (nb, 4, 4)
    body poses X_WB; per global face: face_body (F,) int64, tri (F, 3, 3) m and nrm (F, 3)
    body frame, dirs (F, m, 3) cone edges, area (F,) m², face_link (F,) int64 link index;
    kappa the soft contact's torsion ratio (m; 0: no torsion).
    """

    Mr: np.ndarray
    t: np.ndarray
    perp2: np.ndarray
    rank: np.ndarray
    X: np.ndarray
    face_body: np.ndarray
    tri: np.ndarray
    nrm: np.ndarray
    dirs: np.ndarray
    area: np.ndarray
    face_link: np.ndarray
    kappa: float


@njit(cache=True)
def face_cols(Mb, r, tri, dirs, nrm, kappa, An):
    """Columns (ncol, r) (stored as rows) of a face's problem, ordered as
    ``contact.point_generators`` (corner, edge, torsion sign); returns ncol."""
    m = dirs.shape[0]
    soft = kappa > 0.0
    S = 2 if soft else 1
    # column (j, e, s) = u_e + B_e v_j + s·κ·Mm n (see node_cols)
    for i in range(r):
        tn = 0.0
        if soft:
            tn = kappa * (Mb[i, 3] * nrm[0] + Mb[i, 4] * nrm[1] + Mb[i, 5] * nrm[2])
        for e in range(m):
            dx, dy, dz = dirs[e, 0], dirs[e, 1], dirs[e, 2]
            u = Mb[i, 0] * dx + Mb[i, 1] * dy + Mb[i, 2] * dz
            b0 = Mb[i, 5] * dy - Mb[i, 4] * dz
            b1 = Mb[i, 3] * dz - Mb[i, 5] * dx
            b2 = Mb[i, 4] * dx - Mb[i, 3] * dy
            for j in range(3):
                v = u + b0 * tri[j, 0] + b1 * tri[j, 1] + b2 * tri[j, 2]
                col = (j * m + e) * S
                An[col, i] = v + tn
                if soft:
                    An[col + 1, i] = v - tn
    col = 3 * m * S
    return col


@njit(cache=True)
def node_cols(Mb, r, corners, dirs, ndir, soft, An):
    """Columns of a node's bounding cone: 8 corners × ndir edges (+ ±pure moments for soft
    contacts, which contain every torsional moment); returns ncol."""
    # column (j, e) = Mf d_e + Mm (c_j × d_e) = u_e + B_e c_j with u_e = Mf d_e and
    # B_e = −Mm [d_e]×: per edge 6 + 18 numbers, per column 18 multiply-adds (not 42)
    for e in range(ndir):
        dx, dy, dz = dirs[e, 0], dirs[e, 1], dirs[e, 2]
        for i in range(r):
            u = Mb[i, 0] * dx + Mb[i, 1] * dy + Mb[i, 2] * dz
            b0 = Mb[i, 5] * dy - Mb[i, 4] * dz
            b1 = Mb[i, 3] * dz - Mb[i, 5] * dx
            b2 = Mb[i, 4] * dx - Mb[i, 3] * dy
            for j in range(8):
                An[j * ndir + e, i] = (u + b0 * corners[j, 0] + b1 * corners[j, 1]
                                       + b2 * corners[j, 2])
    col = 8 * ndir
    if soft:
        for a in range(3):
            for sg in range(2):
                for i in range(r):
                    An[col, i] = Mb[i, 3 + a] if sg == 0 else -Mb[i, 3 + a]
                col += 1
    return col


@njit(cache=True)
def nnls_scratch(R, C):
    """Scratch of the NNLS kernel for R rows and C columns: At (C, R) (generator columns
    stored as rows), then the kernel's work arrays."""
    return (np.zeros((C, R)), np.zeros(C), np.zeros(R), np.zeros(C),
            np.zeros(C, dtype=np.bool_), np.zeros(C, dtype=np.bool_),
            np.zeros(C, dtype=np.int64), np.zeros((C, C + R)), np.zeros(C), np.zeros(C))
