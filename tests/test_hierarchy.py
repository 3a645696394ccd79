"""Surface hierarchy: every node's NNLS bound is ≤ the residual of every face below it."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.optimize import nnls

from touchloc.localize.columns import Problem
from touchloc.localize.contact import ContactModel, cone_directions
from touchloc.localize.facefit import brute_force, node_bound
from touchloc.localize.hierarchy import (
    NODE_DIRS,
    TREE_VERSIONS,
    build_tree,
    build_tree_v3,
    cached_tree,
    surface_hash,
)
from touchloc.localize.hygiene import buried_faces


def _problem(Mr, t, perp2, rank, fb, T, dirs, N, kappa):
    F = len(T)
    return Problem(Mr, t, perp2, rank, np.tile(np.eye(4), (len(rank), 1, 1)), fb, T, N, dirs,
                   np.ones(F), np.zeros(F, dtype=np.int64), float(kappa))


def _sphereish(seed=0):
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.06)
    rng = np.random.default_rng(seed)
    v = m.vertices * (1 + 0.3 * rng.random((len(m.vertices), 1))) + [0.1, 0.0, 0.2]
    T = v[m.faces]
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    return T, n / np.linalg.norm(n, axis=1, keepdims=True)


@pytest.mark.parametrize("kind", ["friction", "frictionless", "soft"])
def test_bound_below_every_leaf(kind):
    T, N = _sphereish()
    cm = ContactModel(kind=kind, mu=0.5)
    tree = build_tree(T, N, cm, leaf_size=4)
    assert sorted(tree.perm) == list(range(len(T)))
    rng = np.random.default_rng(1)
    kappa = cm.torsion if kind == "soft" else 0.0
    from touchloc.localize.contact import cone_directions

    dirs = cone_directions(N, cm)
    fb = np.zeros(len(T), dtype=np.int64)
    for _ in range(6):
        r = int(rng.integers(1, 7))
        Mr = np.zeros((1, 6, 6))
        Mr[0, :r] = rng.normal(size=(r, 6))
        t = np.zeros((1, 6))
        t[0, :r] = rng.normal(size=r) * 2
        perp2, rank = np.array([0.3]), np.array([r])
        r2 = np.zeros(len(T))
        P = _problem(Mr, t, perp2, rank, fb, T, dirs, N, kappa)
        brute_force(P, r2)
        for nd in rng.choice(tree.n_nodes, size=40, replace=False):
            b = node_bound(P, 0, tree.corners[nd], tree.dirs[nd], tree.ndir[nd])
            leaves = r2[tree.faces(nd)]
            assert b <= leaves.min() * (1 + 1e-9) + 1e-12


def test_cache_roundtrip(tmp_path, monkeypatch):
    monkeypatch.setenv("TOUCHLOC_CACHE", str(tmp_path))
    T, N = _sphereish(2)
    cm = ContactModel()
    a = cached_tree(T, N, cm)
    assert len(list(tmp_path.glob("tree-*.npz"))) == 1
    b = cached_tree(T, N, cm)
    np.testing.assert_array_equal(a.perm, b.perm)
    np.testing.assert_array_equal(a.corners, b.corners)
    assert surface_hash(T) != surface_hash(T * 1.001)


@pytest.mark.parametrize("build", [build_tree, build_tree_v3], ids=["v4", "v3"])
def test_tree_partitions_and_contains_its_faces(build):
    """Both tree versions: children split their parent's face range, leaves are small, every
    node's box holds its faces' vertices and its cone every edge of their friction cones
    (a non-negative combination of the node's edges, checked by an independent NNLS)."""
    T, N = _sphereish(4)
    cm = ContactModel(kind="friction", mu=0.5)
    tree = build(T, N, cm, leaf_size=4)
    assert sorted(tree.perm) == list(range(len(T)))
    dirs_f = cone_directions(N, cm)
    for nd in range(tree.n_nodes):
        s, e = tree.start[nd], tree.end[nd]
        a, b = tree.child[nd]
        if a < 0:
            assert 1 <= e - s <= 4
        else:
            assert (tree.start[a], tree.end[a], tree.start[b], tree.end[b]) == \
                (s, tree.end[a], tree.end[a], e)
            assert tree.depth[a] == tree.depth[b] == tree.depth[nd] + 1
        faces = tree.faces(nd)
        C = tree.corners[nd]
        E = np.stack([C[4] - C[0], C[2] - C[0], C[1] - C[0]])
        u = (T[faces].reshape(-1, 3) - C[0]) @ E.T / (E * E).sum(axis=1)
        assert (u >= -1e-9).all() and (u <= 1 + 1e-9).all()
        G = tree.dirs[nd, :tree.ndir[nd]].T
        for d in dirs_f[faces].reshape(-1, 3)[:: max(1, 8 * len(faces) // 64)]:
            assert nnls(G, d / np.linalg.norm(d))[1] < 1e-9


def test_tree_versions_cached_apart(tmp_path, monkeypatch):
    monkeypatch.setenv("TOUCHLOC_CACHE", str(tmp_path))
    T, N = _sphereish(2)
    for v in TREE_VERSIONS:
        cached_tree(T, N, ContactModel(), version=v)
    assert len(list(tmp_path.glob("tree-*.npz"))) == len(TREE_VERSIONS)
    with pytest.raises(ValueError, match="tree version"):
        cached_tree(T, N, ContactModel(), version=2)


def test_normals_split_narrow_cones():
    # a box: every leaf is flat, so each leaf cone is no wider than one friction cone
    m = trimesh.creation.box(extents=[0.1, 0.2, 0.3]).subdivide().subdivide()
    T = m.vertices[m.faces]
    N = m.face_normals
    tree = build_tree(T, N, ContactModel(), leaf_size=4)
    leaves = np.flatnonzero(tree.child[:, 0] < 0)
    assert (tree.ndir[leaves] == NODE_DIRS).all()  # no leaf needs the whole-space cone


def test_bad_input_rejected():
    T, N = _sphereish()
    T = T.copy()
    T[3, 1, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        build_tree(T, N, ContactModel())
    with pytest.raises(ValueError, match="zero faces"):
        build_tree(np.zeros((0, 3, 3)), np.zeros((0, 3)), ContactModel())


def test_buried_faces_found():
    outer = trimesh.creation.box(extents=[0.2, 0.2, 0.2])
    inner = trimesh.creation.icosphere(subdivisions=1, radius=0.05)
    far = trimesh.creation.icosphere(subdivisions=1, radius=0.05)
    far.apply_translation([1.0, 0, 0])
    parts = [outer, inner, far]
    T = np.concatenate([p.vertices[p.faces] for p in parts])
    N = np.concatenate([p.face_normals for p in parts])
    mask = buried_faces(T, N)
    n0, n1 = len(outer.faces), len(inner.faces)
    assert not mask[:n0].any()
    assert mask[n0:n0 + n1].all()
    assert not mask[n0 + n1:].any()
