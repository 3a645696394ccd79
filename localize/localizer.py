"""The Localizer: detect a contact from τ and name where it is, with its uncertainty.

Strategies (DESIGN §3, §5):

- ``hierarchical`` (default): certified best-first branch and bound over per-body face
  hierarchies (:mod:`hierarchy`, :func:`search.branch_and_bound`). Faces leave the search in
  exact residual order, so the best face, the ranked hypotheses and the region are those of
  brute force, at a small fraction of the NNLS solves.
- ``brute-force``: every face, the reference (:func:`search.brute_force`).
- ``particle``: a contact particle filter (:mod:`particle`), the baseline; it also takes a
  stream of measurements through :meth:`Localizer.update`.

Faces buried inside another part of their body are dropped first (``hygiene=True``,
:mod:`hygiene`): they can never be touched and fit force lines through the body exactly.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from touchloc.localize import search
from touchloc.localize.checks import as_vector
from touchloc.localize.contact import (
    ContactModel,
    cone_directions,
    corner_weights,
    point_generators,
)
from touchloc.localize.detect import noise_cholesky, threshold
from touchloc.localize.hierarchy import cached_tree
from touchloc.localize.hygiene import cached_buried
from touchloc.localize.model import RobotModel
from touchloc.localize.solver import contact_points, wrenches

STRATEGIES = ("hierarchical", "brute-force", "particle")


@dataclass
class Hypothesis:
    """One single-contact explanation of τ: a face of a link, a point, a force (world frame).

    residual is the whitened squared residual (chi-square distributed for the true face);
    p_value its upper tail under chi-square with n degrees of freedom.
    """

    link: str
    body: str
    face: int
    residual: float
    point_world: np.ndarray
    normal_world: np.ndarray
    force_world: np.ndarray
    p_value: float
    confidence: float = float("nan")


@dataclass
class Region:
    """Every face whose fit is under the noise threshold: the answer's uncertainty.

    points (M, 3) world contact points, links (M,) link names, faces (M,) face ids within
    their body, bodies (M,) body names; ``count`` counts every such face found even when the
    arrays are capped (truncated). Past the cap, ``unresolved`` maps body name → face ids (k,)
    not listed: for brute force the rest of the region, for the hierarchical search the faces
    of clusters whose lower bound is still under the threshold (they may or may not fit: the
    region's conservative hull).
    """

    points: np.ndarray
    links: list[str]
    faces: np.ndarray
    count: int
    truncated: bool
    threshold: float
    bodies: list[str] = field(default_factory=list)
    unresolved: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return self.count

    def __array__(self, dtype=None, copy=None):
        return self.points if dtype is None else self.points.astype(dtype)

    @property
    def spread(self) -> float:
        """Largest distance (m) of a region point from the region's mean."""
        if len(self.points) == 0:
            return 0.0
        return float(np.linalg.norm(self.points - self.points.mean(axis=0), axis=1).max())

    @property
    def n_unresolved(self) -> int:
        return int(sum(len(v) for v in self.unresolved.values()))

    def summary(self) -> dict:
        """Count, unresolved count, links (name → faces) and spread (m) of the region."""
        links: dict[str, int] = {}
        for lk in self.links:
            links[lk] = links.get(lk, 0) + 1
        return {"count": self.count, "unresolved": self.n_unresolved, "links": links,
                "spread_m": self.spread, "truncated": self.truncated}

    def contains(self, link: str, p_W: np.ndarray, tol: float = 0.0) -> bool:
        """Is world point ``p_W`` on ``link`` within ``tol`` m of a region point?"""
        sel = [i for i, lk in enumerate(self.links) if lk == link]
        if not sel:
            return False
        d = np.linalg.norm(self.points[sel] - np.asarray(p_W), axis=1)
        return bool(d.min() <= tol)

    def contains_face(self, body: str, face: int) -> bool:
        """Is face ``face`` of body ``body`` in the region (or in an unresolved cluster)?"""
        for b, f in zip(self.bodies, self.faces):
            if b == body and f == face:
                return True
        u = self.unresolved.get(body)
        return bool(u is not None and np.any(u == face))


@dataclass
class Estimate:
    """What the localizer concluded from one (q, τ)."""

    detected: bool
    statistic: float
    threshold: float
    best: Hypothesis | None
    hypotheses: list[Hypothesis]
    region: Region
    observability: dict[str, str]
    stats: dict[str, float] = field(default_factory=dict)


def _observability(rank: int) -> str:
    # a link moved by k joints gives k equations for 5 unknowns (DESIGN §3)
    return "unique" if rank >= 6 else ("finite" if rank == 5 else "family")


@dataclass
class SearchIndex:
    """Every searched face of every body, concatenated in tree order, plus the trees' nodes.

    bodies (nb,) indices into ``model.bodies``; face_body (F,) index into ``bodies``;
    face_id (F,) face index within its body; tri (F, 3, 3), nrm (F, 3), dirs (F, m, 3) in the
    body frame; area (F,); face_link (F,) link name index per body; node arrays as
    :class:`hierarchy.Tree` with global ids; roots (nb,) root node per body.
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


def build_index(model: RobotModel, contact: ContactModel, hygiene: bool = True,
                leaf_size: int = 4, use_cache: bool = True, trees: bool = True) -> SearchIndex:
    """Concatenate every body's searchable faces (buried ones dropped) and their trees."""
    parts = []
    dropped = {}
    n_off = 0
    f_off = 0
    for k, body in enumerate(model.bodies):
        T, N = body.triangles, body.normals
        ok = np.isfinite(T).all(axis=(1, 2)) & np.isfinite(N).all(axis=1)
        if hygiene and body.n_faces:
            bur = cached_buried(T, N, use_cache=use_cache)
            ok &= ~bur
            dropped[body.name] = int(bur.sum())
        keep = np.flatnonzero(ok)
        if len(keep) == 0:
            continue
        if trees:
            tree = cached_tree(T[keep], N[keep], contact, leaf_size=leaf_size,
                               use_cache=use_cache)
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
    return SearchIndex(
        bodies=np.array([k for k, _, _, _, _ in parts], dtype=np.int64), face_body=face_body,
        face_id=face_id, tri=tri, nrm=nrm, dirs=dirs, area=area, roots=roots, start=start,
        end=end, child=child, depth=depth, corners=corners, ndirs=ndirs, ndir=ndir,
        dropped_buried=dropped)


class Localizer:
    """Localize single contacts on a :class:`RobotModel` from joint torques.

    friction: Coulomb μ (0 for frictionless contacts); noise_std: torque noise (N·m, scalar,
    per joint, or covariance); strategy: 'hierarchical' | 'brute-force' | 'particle';
    contact: override the contact model ('frictionless' | 'friction' | 'soft');
    false_alarm_rate: of the detector; confidence: coverage level of ``est.region``;
    n_hypotheses: ranked alternatives returned; max_region: cap on region faces listed (the
    hierarchical search stops enumerating there and reports the rest as unresolved);
    hygiene: drop buried faces; leaf_size: faces per tree leaf; use_cache: disk cache for
    trees and hygiene masks; particle: keyword options of :class:`particle.ParticleFilter`.
    """

    def __init__(
        self,
        model: RobotModel,
        friction: float = 0.5,
        noise_std: float | np.ndarray = 0.05,
        strategy: str = "hierarchical",
        contact: str | None = None,
        cone_edges: int = 8,
        torsion: float = 0.01,
        false_alarm_rate: float = 1e-6,
        confidence: float = 0.95,
        n_hypotheses: int = 10,
        max_region: int = 200,
        hygiene: bool = True,
        leaf_size: int = 4,
        use_cache: bool = True,
        heap_budget: int = 400_000,
        particle: dict | None = None,
    ) -> None:
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
        if not 0.0 < confidence < 1.0:
            raise ValueError(f"confidence must be in (0, 1), got {confidence}")
        if n_hypotheses < 1 or max_region < 1:
            raise ValueError("n_hypotheses and max_region must be >= 1")
        if not (np.isfinite(friction) and friction >= 0):
            raise ValueError(f"friction must be finite and >= 0, got {friction}")
        kind = contact or ("frictionless" if friction == 0 else "friction")
        self.model = model
        self.contact = ContactModel(kind=kind, mu=friction if friction else 0.5, edges=cone_edges,
                                    torsion=torsion)
        self.kappa = float(torsion) if kind == "soft" else 0.0
        self.strategy = strategy
        n = model.n_joints
        self.L = noise_cholesky(noise_std, n)
        self.Linv = np.ascontiguousarray(np.linalg.inv(self.L))
        self.false_alarm_rate = false_alarm_rate
        self.confidence = confidence
        self.n_hypotheses = int(n_hypotheses)
        self.max_region = int(max_region)
        self.detect_threshold = threshold(n, false_alarm_rate)
        self.region_threshold = float(chi2.ppf(confidence, n))
        self.index = build_index(model, self.contact, hygiene=hygiene, leaf_size=leaf_size,
                                 use_cache=use_cache, trees=strategy == "hierarchical")
        ix = self.index
        ch = model.chain
        self._chain = (np.ascontiguousarray(ch.X_PJ, dtype=float),
                       np.ascontiguousarray(ch.joint_type, dtype=np.int64),
                       np.ascontiguousarray(ch.axis_J, dtype=float),
                       np.ascontiguousarray(ch.q_index, dtype=np.int64),
                       np.ascontiguousarray(ch.parent, dtype=np.int64),
                       np.ascontiguousarray(ch.child_of_joint, dtype=np.int64),
                       np.ascontiguousarray(ch.ancestors, dtype=np.bool_))
        self._roots = np.array([model.bodies[k].root for k in ix.bodies], dtype=np.int64)
        nb = len(ix.bodies)
        self._X = np.zeros((nb, 4, 4))
        self._A = np.zeros((nb, n, 6))
        self._Mr = np.zeros((nb, 6, 6))
        self._t = np.zeros((nb, 6))
        self._perp2 = np.zeros(nb)
        self._rank = np.zeros(nb, dtype=np.int64)
        self.ncol = 3 * ix.dirs.shape[1] * (2 if self.kappa > 0 else 1)
        bnames = [model.bodies[k] for k in ix.bodies]
        self._link_names = np.array([b.links[b.face_link[f]] for b, f in
                                     ((bnames[bi], fi) for bi, fi in
                                      zip(ix.face_body, ix.face_id))], dtype=object)
        if strategy == "hierarchical":
            H = int(heap_budget)
            self._hk = np.zeros(H)
            self._hd = np.zeros(H, dtype=np.int64)
            self._hi = np.zeros(H, dtype=np.int64)
            self._pool_face = np.zeros(H, dtype=np.int64)
            self._pool_r2 = np.zeros(H)
            self._pool_beta = np.zeros((H, self.ncol))
            self._emit = np.zeros(self.max_region + self.n_hypotheses + 2048, dtype=np.int64)
            self._counters = np.zeros(5, dtype=np.int64)
        self.particle_filter = None
        if strategy == "particle":
            from touchloc.localize.particle import ParticleFilter

            self.particle_filter = ParticleFilter(self, **(particle or {}))

    # ---- per-query preparation -------------------------------------------------------------

    def prepare(self, q: np.ndarray, tau: np.ndarray) -> float:
        """Kinematics and reduced problems of every body at (q, τ); returns whitened ||τ||²."""
        search.body_maps(q, *self._chain, self._roots, self._X, self._A)
        return float(search.reduce_bodies(self._A, self.Linv, tau, 1e-9, self._Mr, self._t,
                                          self._perp2, self._rank))

    def _kernel_args(self):
        ix = self.index
        return (self._Mr, self._t, self._perp2, self._rank, ix.face_body, ix.tri, ix.dirs,
                ix.nrm, self.kappa)

    def solve_faces(self, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (K,) and coefficients (K, ncol) of global faces ``g`` at the prepared q."""
        g = np.ascontiguousarray(g, dtype=np.int64)
        r2 = np.zeros(len(g))
        beta = np.zeros((len(g), self.ncol))
        search.solve_faces(*self._kernel_args(), g, r2, beta)
        return r2, beta

    # ---- public ----------------------------------------------------------------------------

    def localize(self, q: np.ndarray, tau: np.ndarray, force: bool = False) -> Estimate:
        """Detect and localize from joint positions ``q`` (n,) and disturbance ``tau`` (n,) N·m.

        With ``force`` the contact is localized even when the detector does not fire.
        Raises ``ValueError`` for vectors of the wrong length or with non-finite entries.
        """
        t0 = time.perf_counter()
        n = self.model.n_joints
        q = as_vector(q, "q", n)
        tau = as_vector(tau, "tau", n)
        stat = self.prepare(q, tau)
        detected = stat > self.detect_threshold
        if not (detected or force):
            return self._empty(stat, t0)
        if self.strategy == "hierarchical":
            est = self._hierarchical(stat)
        elif self.strategy == "brute-force":
            est = self._brute_force(stat)
        else:
            est = self.particle_filter.localize(q, tau, stat)
        est.detected = bool(detected)
        est.stats["time_ms"] = 1e3 * (time.perf_counter() - t0)
        return est

    def update(self, q: np.ndarray, tau: np.ndarray) -> Estimate:
        """One step of the particle filter on a stream of measurements (strategy 'particle').

        The particles persist between calls (Manuelli & Tedrake 2016); call :meth:`reset` when
        the contact ends. Other strategies simply localize each sample.
        """
        if self.particle_filter is None:
            return self.localize(q, tau)
        t0 = time.perf_counter()
        n = self.model.n_joints
        q = as_vector(q, "q", n)
        tau = as_vector(tau, "tau", n)
        stat = self.prepare(q, tau)
        est = self.particle_filter.step(q, tau, stat)
        est.detected = bool(stat > self.detect_threshold)
        est.stats["time_ms"] = 1e3 * (time.perf_counter() - t0)
        return est

    def reset(self) -> None:
        """Forget the particle filter's state (a new contact)."""
        if self.particle_filter is not None:
            self.particle_filter.reset()

    # ---- strategies ------------------------------------------------------------------------

    def _band(self, stat: float) -> float:
        # residuals this close to the best are exact ties (same wrench, other faces)
        return 1e-11 * max(stat, 1e-300) + 1e-15

    def _brute_force(self, stat: float) -> Estimate:
        ix = self.index
        r2 = np.empty(len(ix.face_body))
        search.brute_force(*self._kernel_args(), r2)
        order = np.argsort(r2, kind="stable")
        best = r2[order[0]]
        n_tie = int(np.searchsorted(r2[order], best + self._band(stat), side="right"))
        inside = order[: int(np.searchsorted(r2[order], self.region_threshold, side="right"))]
        count = len(inside)
        inside = inside[: self.max_region]
        top = order[: max(self.n_hypotheses, n_tie)]
        sel = np.unique(np.concatenate([top, inside]))
        _, beta = self.solve_faces(sel)
        pos = {int(g): i for i, g in enumerate(sel)}
        conf = self._link_confidence(r2, np.arange(len(r2)), best)
        stats = {"nnls_solves": float(len(r2)), "faces": float(len(r2)), "nodes_expanded": 0.0}
        unlisted: dict[str, np.ndarray] = {}
        if count > len(inside):
            rest = order[len(inside):count]
            for bi in np.unique(ix.face_body[rest]):
                name = self.model.bodies[ix.bodies[bi]].name
                unlisted[name] = ix.face_id[rest[ix.face_body[rest] == bi]]
        return self._finish(stat, top, r2[top], beta[[pos[int(g)] for g in top]], n_tie,
                            inside, beta[[pos[int(g)] for g in inside]], count,
                            count > len(inside), unlisted, conf, stats)

    def _hierarchical(self, stat: float) -> Estimate:
        ix = self.index
        c = self._counters
        search.branch_and_bound(
            self._Mr, self._t, self._perp2, self._rank, ix.roots, ix.start, ix.end, ix.child,
            ix.depth, ix.corners, ix.ndirs, ix.ndir, ix.face_body, ix.tri, ix.dirs, ix.nrm,
            self.kappa, self.n_hypotheses, self.region_threshold, self._band(stat),
            self.max_region, self._hk, self._hd, self._hi, self._pool_face, self._pool_r2,
            self._pool_beta, self._emit, c)
        n_emit, size, expanded, solves, status = (int(v) for v in c)
        if status == search.BUDGET or n_emit == 0:
            # a buffer ran out (never seen on real meshes): the reference answer instead
            est = self._brute_force(stat)
            est.stats["fallback"] = 1.0
            return est
        slots = self._emit[:n_emit]
        g = self._pool_face[slots]
        r2 = self._pool_r2[slots]
        beta = self._pool_beta[slots]
        best = r2[0]
        n_tie = int(np.searchsorted(r2, best + self._band(stat), side="right"))
        n_in = int(np.searchsorted(r2, self.region_threshold, side="right"))
        top = slice(0, max(self.n_hypotheses, n_tie))
        unresolved: dict[str, np.ndarray] = {}
        truncated = status == search.TRUNCATED
        if truncated:
            keys, items = self._hk[:size], self._hi[:size]
            pend = items[keys <= self.region_threshold]
            faces = [self._pool_face[-pend[pend < 0] - 1]]
            for nd in pend[pend >= 0]:
                faces.append(np.arange(ix.start[nd], ix.end[nd]))
            gp = np.concatenate(faces)
            for bi in np.unique(ix.face_body[gp]):
                name = self.model.bodies[ix.bodies[bi]].name
                unresolved[name] = ix.face_id[gp[ix.face_body[gp] == bi]]
        conf = self._link_confidence(r2, g, best)
        stats = {"nnls_solves": float(solves), "nodes_expanded": float(expanded),
                 "faces": float(len(ix.face_body)), "emitted": float(n_emit)}
        return self._finish(stat, g[top], r2[top], beta[top], n_tie, g[:n_in], beta[:n_in],
                            n_in, truncated, unresolved, conf, stats)

    # ---- shared assembly -------------------------------------------------------------------

    def _link_confidence(self, r2: np.ndarray, g: np.ndarray, best: float) -> dict[str, float]:
        # area-weighted likelihood per link over the faces evaluated (all of them for brute
        # force; for branch and bound the rest lie above the threshold, negligible weight)
        w = np.exp(-0.5 * (r2 - best)) * self.index.area[g]
        links = self._link_names[g]
        total = w.sum()
        out: dict[str, float] = {}
        for lk in np.unique(links):
            out[str(lk)] = float(w[links == lk].sum() / total) if total > 0 else 0.0
        return out

    def points(self, g: np.ndarray, beta: np.ndarray):
        """World contact points, forces and normals (K, 3) each of global faces ``g`` (K,)
        with fitted coefficients ``beta`` (K, ncol), at the prepared configuration."""
        ix = self.index
        out_p = np.zeros((len(g), 3))
        out_f = np.zeros((len(g), 3))
        out_n = np.zeros((len(g), 3))
        fb = ix.face_body[g]
        for bi in np.unique(fb):
            sel = np.flatnonzero(fb == bi)
            gs = g[sel]
            T, N = ix.tri[gs], ix.nrm[gs]
            G = point_generators(T, N, self.contact)
            w = wrenches(G, beta[sel])
            cw = corner_weights(beta[sel], 3)
            p_B = contact_points(T, N, w, cw, self._rank[bi] >= 6)
            R, t = self._X[bi, :3, :3], self._X[bi, :3, 3]
            out_p[sel] = p_B @ R.T + t
            out_f[sel] = w[:, :3] @ R.T
            out_n[sel] = N @ R.T
        return out_p, out_f, out_n

    def _finish(self, stat, top, top_r2, top_beta, n_tie, reg, reg_beta, count, truncated,
                unresolved, conf, stats) -> Estimate:
        ix = self.index
        top = np.asarray(top, dtype=np.int64)
        p, f, nrm = self.points(top, top_beta)
        pv = chi2.sf(top_r2, self.model.n_joints)
        hyps = []
        for i, g in enumerate(top):
            body = self.model.bodies[ix.bodies[ix.face_body[g]]]
            hyps.append(Hypothesis(
                link=str(self._link_names[g]), body=body.name, face=int(ix.face_id[g]),
                residual=float(top_r2[i]), point_world=p[i], normal_world=nrm[i],
                force_world=f[i], p_value=float(pv[i])))
        if n_tie > 1:
            # exact ties: the same wrench explained by faces further along its line of
            # action; the contact is where the line enters the surface first (DESIGN §3)
            ties = hyps[:n_tie]
            f_dir = ties[0].force_world / max(np.linalg.norm(ties[0].force_world), 1e-300)
            s = np.array([h.point_world @ f_dir for h in ties])
            # coplanar neighbours meet the line at the same point: then the better fit wins,
            # and among equal fits the lower (link, face) for a strategy-independent answer
            near = np.flatnonzero(s <= s.min() + 1e-6)
            first = min(near, key=lambda i: (ties[i].residual, ties[i].body, ties[i].face))
            hyps.insert(0, hyps.pop(int(first)))
        hyps = hyps[: self.n_hypotheses]
        for h in hyps:
            h.confidence = conf.get(h.link, 0.0)
        reg = np.asarray(reg, dtype=np.int64)
        rp, _, _ = self.points(reg, reg_beta) if len(reg) else (np.zeros((0, 3)), None, None)
        region = Region(
            points=rp, links=[str(x) for x in self._link_names[reg]], faces=ix.face_id[reg],
            count=int(count), truncated=bool(truncated), threshold=self.region_threshold,
            bodies=[self.model.bodies[ix.bodies[b]].name for b in ix.face_body[reg]],
            unresolved=unresolved)
        obs = {}
        for bi, k in enumerate(ix.bodies):
            for lk in self.model.bodies[k].links:
                obs[lk] = _observability(int(self._rank[bi]))
        return Estimate(True, stat, self.detect_threshold, hyps[0], hyps, region, obs, stats)

    def _empty(self, stat: float, t0: float) -> Estimate:
        empty = Region(np.zeros((0, 3)), [], np.zeros(0, dtype=np.int64), 0, False,
                       self.region_threshold)
        return Estimate(False, stat, self.detect_threshold, None, [], empty, {},
                        {"time_ms": 1e3 * (time.perf_counter() - t0)})
