"""The search index: every searchable face of a model's bodies and their trees, concatenated.

Faces are addressed globally (all bodies' faces, each body's in its tree order), so the
compiled searches run over all bodies at once. Buried faces (:mod:`hygiene`) are left out.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from touchloc.localize.contact import ContactModel, cone_directions
from touchloc.localize.hierarchy import TREE_VERSIONS, cached_tree
from touchloc.localize.hygiene import cached_buried
from touchloc.localize.model import RobotModel

#: index versions: version N builds trees of version N (:data:`hierarchy.TREE_VERSIONS`) over
#: the faces that hygiene of version N (:data:`hygiene.VERSIONS`) leaves; 4 is the default,
#: 3 what the recovery envs released so far were built on
INDEX_VERSIONS = TREE_VERSIONS
INDEX_VERSION = INDEX_VERSIONS[-1]


@dataclass
class SearchIndex:
    """Every searched face of every body, concatenated in tree order, plus the trees' nodes.

    bodies (nb,) indices into ``model.bodies``; face_body (F,) index into ``bodies``;
    face_id (F,) face index within its body; tri (F, 3, 3), nrm (F, 3), dirs (F, m, 3) in the
    body frame; area (F,); face_link (F,) link name index per body; node arrays as
    :class:`hierarchy.Tree` with global ids; roots (nb,) root node per body; per node also
    diag (N,) bounding-box diagonal (m), node_cen (N, 3) area-weighted centroid (body frame),
    node_area (N,) and node_rep (N,) a representative global face; body_names (nb,) the
    bodies' names, link_names (F,) each face's link name (object array).
    """

    bodies: np.ndarray
    face_body: np.ndarray
    face_id: np.ndarray
    tri: np.ndarray
    nrm: np.ndarray
    dirs: np.ndarray
    area: np.ndarray
    roots: np.ndarray
    start: np.ndarray
    end: np.ndarray
    child: np.ndarray
    depth: np.ndarray
    corners: np.ndarray
    ndirs: np.ndarray
    ndir: np.ndarray
    dropped_buried: dict[str, int]
    body_names: list[str] = None
    link_names: np.ndarray = None
    diag: np.ndarray = None
    node_cen: np.ndarray = None
    node_area: np.ndarray = None
    node_rep: np.ndarray = None


def build_index(model: RobotModel, contact: ContactModel, hygiene: bool = True,
                leaf_size: int = 4, use_cache: bool = True, trees: bool = True,
                version: int = INDEX_VERSION) -> SearchIndex:
    """Concatenate every body's searchable faces (buried ones dropped) and their trees, of
    index ``version`` (:data:`INDEX_VERSIONS`)."""
    if version not in INDEX_VERSIONS:
        raise ValueError(f"index version must be one of {INDEX_VERSIONS}, got {version!r}")
    parts = []
    dropped = {}
    n_off = 0
    f_off = 0
    # a cold build (no cached trees) takes seconds on a large mesh (minutes for version 3)
    bar = tqdm(model.bodies, desc=f"touchloc: indexing {Path(model.source).name or 'model'}",
               unit="body", delay=1.0, leave=False, disable=None)
    for k, body in enumerate(bar):
        T, N = body.triangles, body.normals
        ok = np.isfinite(T).all(axis=(1, 2)) & np.isfinite(N).all(axis=1)
        if hygiene and body.n_faces:
            bur = cached_buried(T, N, use_cache=use_cache, version=version)
            ok &= ~bur
            dropped[body.name] = int(bur.sum())
        keep = np.flatnonzero(ok)
        if len(keep) == 0:
            continue
        if trees:
            tree = cached_tree(T[keep], N[keep], contact, leaf_size=leaf_size,
                               use_cache=use_cache, version=version)
            perm = keep[tree.perm]
        else:
            tree, perm = None, keep
        parts.append((k, perm, tree, n_off, f_off))
        n_off += tree.n_nodes if tree is not None else 0
        f_off += len(perm)
    if not parts:
        raise ValueError("no searchable faces: every body's surface is empty or buried")
    cat = np.concatenate
    face_body = cat([np.full(len(p), i, dtype=np.int64) for i, (_, p, _, _, _) in
                     enumerate(parts)])
    face_id = cat([p for _, p, _, _, _ in parts]).astype(np.int64)
    tri = np.ascontiguousarray(cat([model.bodies[k].triangles[p] for k, p, _, _, _ in parts]))
    nrm = np.ascontiguousarray(cat([model.bodies[k].normals[p] for k, p, _, _, _ in parts]))
    area = cat([model.bodies[k].areas[p] for k, p, _, _, _ in parts])
    dirs = np.ascontiguousarray(cone_directions(nrm, contact))
    if trees:
        def node_cat(attr, shift=None):
            out = []
            for _, _, tr, no, fo in parts:
                a = getattr(tr, attr)
                if shift == "node":
                    a = np.where(a >= 0, a + no, -1)
                elif shift == "face":
                    a = a + fo
                out.append(a)
            return np.ascontiguousarray(cat(out))

        roots = np.array([no for _, _, _, no, _ in parts], dtype=np.int64)
        start, end = node_cat("start", "face"), node_cat("end", "face")
        child, depth = node_cat("child", "node"), node_cat("depth")
        corners, ndirs, ndir = node_cat("corners"), node_cat("dirs"), node_cat("ndir")
    else:
        z = np.zeros(0, dtype=np.int64)
        roots, start, end, depth, ndir = z, z, z, z, z
        child = np.zeros((0, 2), dtype=np.int64)
        corners, ndirs = np.zeros((0, 8, 3)), np.zeros((0, 8, 3))
    # per-node area, centroid and size from prefix sums over the (contiguous) face ranges
    cen = tri.mean(axis=1)
    cs_a = np.concatenate([[0.0], np.cumsum(area)])
    cs_c = np.vstack([np.zeros((1, 3)), np.cumsum(area[:, None] * cen, axis=0)])
    cs_u = np.vstack([np.zeros((1, 3)), np.cumsum(cen, axis=0)])
    node_area = cs_a[end] - cs_a[start]
    cnt = np.maximum(end - start, 1)[:, None]
    safe = np.where(node_area > 0, node_area, 1.0)[:, None]
    node_cen = np.where(node_area[:, None] > 0, (cs_c[end] - cs_c[start]) / safe,
                        (cs_u[end] - cs_u[start]) / cnt)
    diag = np.linalg.norm(corners[:, 7] - corners[:, 0], axis=1) if len(corners) else \
        np.zeros(0)
    bodies = [model.bodies[k] for k, _, _, _, _ in parts]
    link_names = np.array([b.links[b.face_link[f]] for b, f in
                           ((bodies[bi], fi) for bi, fi in zip(face_body, face_id))],
                          dtype=object)
    return SearchIndex(
        bodies=np.array([k for k, _, _, _, _ in parts], dtype=np.int64), face_body=face_body,
        face_id=face_id, tri=tri, nrm=nrm, dirs=dirs, area=area, roots=roots, start=start,
        end=end, child=child, depth=depth, corners=corners, ndirs=ndirs, ndir=ndir,
        dropped_buried=dropped, body_names=[b.name for b in bodies], link_names=link_names,
        diag=np.ascontiguousarray(diag),
        node_cen=np.ascontiguousarray(node_cen), node_area=node_area,
        node_rep=((start + end) // 2).astype(np.int64))


def node_faces(ix: SearchIndex, nodes: np.ndarray) -> np.ndarray:
    """Global faces (k,) under ``nodes`` (k_n,) (their ranges concatenated)."""
    if not len(nodes):
        return np.zeros(0, dtype=np.int64)
    s, e = ix.start[nodes], ix.end[nodes]
    ln = e - s
    off = np.repeat(s - np.concatenate([[0], np.cumsum(ln)[:-1]]), ln)
    return off + np.arange(int(ln.sum()))


def faces_by_body(ix: SearchIndex, gs: np.ndarray) -> dict[str, np.ndarray]:
    """Global faces ``gs`` (k,) grouped by body: body name → face ids within the body."""
    out: dict[str, np.ndarray] = {}
    if not len(gs):
        return out
    fb = ix.face_body[gs]
    order = np.argsort(fb, kind="stable")
    fb, gs = fb[order], gs[order]
    cuts = np.flatnonzero(np.diff(fb)) + 1
    for part_b, part in zip(np.split(fb, cuts), np.split(gs, cuts)):
        out[ix.body_names[part_b[0]]] = ix.face_id[part]
    return out
