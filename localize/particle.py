"""Contact particle filter, after Manuelli & Tedrake (IROS 2016): the baseline.

Particles are contact points on the link surfaces (a face and barycentric coordinates). The
measurement model is the friction-cone NNLS of a single point contact at the particle: its
whitened squared residual ``r`` gives the likelihood ``exp(−r / 2T)``. Motion is a random walk
on the surface (a Gaussian step in the body frame, snapped back to the nearest face), plus a
small share of particles redrawn uniformly by area so a wrong link can be left. Resampling is
systematic (low variance). One ``localize`` call runs ``iterations`` steps on the same
measurement with an annealed temperature; ``update`` runs one step per streamed measurement.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import chi2

from touchloc.localize.estimate import Estimate, Hypothesis, Region, observability
from touchloc.localize.facefit import point_residuals


class ParticleFilter:
    """Particles on the searched surfaces of a :class:`Localizer`.

    n_particles; iterations (per one-shot localize); step (m): random-walk std at the first
    iteration, shrinking geometrically to ``min_step``; redraw: share of particles redrawn
    uniformly each step; anneal: initial temperature (→ 1); seed of the random generator.
    """

    def __init__(self, loc, n_particles: int = 1500, iterations: int = 12, step: float = 0.03,
                 min_step: float = 0.002, redraw: float = 0.05, anneal: float = 30.0,
                 seed: int = 0) -> None:
        self.loc = loc
        ix = loc.index
        self.P = int(n_particles)
        self.iterations = int(iterations)
        self.step_size = float(step)
        self.min_step = float(min_step)
        self.redraw = float(redraw)
        self.anneal = float(anneal)
        self.rng = np.random.default_rng(seed)
        self.cen = ix.tri.mean(axis=1)
        self.cdf = np.cumsum(ix.area) / ix.area.sum()
        self.trees = []
        self.members = []
        for bi in range(len(ix.bodies)):
            sel = np.flatnonzero(ix.face_body == bi)
            self.members.append(sel)
            self.trees.append(cKDTree(self.cen[sel]))
        self.face = None
        self.bary = None
        self.r2 = None

    def reset(self) -> None:
        self.face = None

    def _uniform(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        g = np.minimum(np.searchsorted(self.cdf, self.rng.random(k)), len(self.cdf) - 1)
        u, v = self.rng.random(k), self.rng.random(k)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        return g, np.column_stack([1 - u - v, u, v])

    def _move(self, sigma: float) -> None:
        ix = self.loc.index
        p = np.einsum("kj,kji->ki", self.bary, ix.tri[self.face])
        p = p + self.rng.normal(scale=sigma, size=p.shape)
        fb = ix.face_body[self.face]
        for bi in np.unique(fb):
            sel = np.flatnonzero(fb == bi)
            _, j = self.trees[bi].query(p[sel])
            g = self.members[bi][j]
            T = ix.tri[g]
            # project onto the face plane and clip into the triangle (barycentric)
            e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
            d = p[sel] - T[:, 0]
            a11, a12, a22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
            b1, b2 = (d * e1).sum(1), (d * e2).sum(1)
            det = a11 * a22 - a12 * a12
            u = (a22 * b1 - a12 * b2) / det
            v = (a11 * b2 - a12 * b1) / det
            u, v = np.clip(u, 0, 1), np.clip(v, 0, 1)
            s = u + v
            over = s > 1
            u[over], v[over] = u[over] / s[over], v[over] / s[over]
            self.face[sel] = g
            self.bary[sel] = np.column_stack([1 - u - v, u, v])
        k = int(self.redraw * self.P)
        if k:
            idx = self.rng.choice(self.P, size=k, replace=False)
            self.face[idx], self.bary[idx] = self._uniform(k)

    def _measure(self) -> np.ndarray:
        loc, ix = self.loc, self.loc.index
        p = np.einsum("kj,kji->ki", self.bary, ix.tri[self.face])
        n = ix.nrm[self.face]
        dirs = ix.dirs[self.face]
        m = dirs.shape[1] * (2 if loc.kappa > 0 else 1)
        r2 = np.zeros(self.P)
        self.beta = np.zeros((self.P, m))
        point_residuals(loc._problem, ix.face_body[self.face], np.ascontiguousarray(p), n,
                        np.ascontiguousarray(dirs), r2, self.beta)
        self.r2 = r2
        return r2

    def _resample(self, temp: float) -> None:
        w = np.exp(-0.5 * (self.r2 - self.r2.min()) / temp)
        w /= w.sum()
        u = (self.rng.random() + np.arange(self.P)) / self.P
        idx = np.minimum(np.searchsorted(np.cumsum(w), u), self.P - 1)
        self.face, self.bary, self.r2 = self.face[idx], self.bary[idx], self.r2[idx]

    def step(self, q, tau, stat, temp: float = 1.0, sigma: float | None = None):
        """One predict–update–resample cycle at the prepared (q, τ); returns an Estimate."""
        if self.face is None:
            self.face, self.bary = self._uniform(self.P)
        else:
            self._move(self.min_step if sigma is None else sigma)
        self._measure()
        est = self._estimate(stat)
        self._resample(temp)
        return est

    def localize(self, q, tau, stat):
        """One-shot: ``iterations`` annealed steps from a uniform start on one measurement."""
        self.reset()
        K = max(self.iterations, 1)
        for i in range(K):
            frac = i / max(K - 1, 1)
            temp = self.anneal ** (1.0 - frac)
            sigma = self.step_size * (self.min_step / self.step_size) ** frac
            self.step(q, tau, stat, temp=temp, sigma=sigma)
        self._measure()
        est = self._estimate(stat)
        est.stats["nnls_solves"] = float(self.P * (K + 1))
        return est

    def _estimate(self, stat):
        loc, ix = self.loc, self.loc.index
        order = np.argsort(self.r2, kind="stable")
        p_B = np.einsum("kj,kji->ki", self.bary, ix.tri[self.face])
        m = ix.dirs.shape[1]
        hyps = []
        seen = set()
        for k in order:
            g = int(self.face[k])
            if g in seen:
                continue
            seen.add(g)
            bi = ix.face_body[g]
            R, t = loc._X[bi, :3, :3], loc._X[bi, :3, 3]
            d = ix.dirs[g]
            beta = self.beta[k].reshape(m, -1).sum(axis=1)
            f_B = beta @ d
            hyps.append(Hypothesis(
                link=str(loc._link_names[g]), body=loc.model.bodies[ix.bodies[bi]].name,
                face=int(ix.face_id[g]), residual=float(self.r2[k]),
                point_world=R @ p_B[k] + t, normal_world=R @ ix.nrm[g], force_world=R @ f_B,
                p_value=float(chi2.sf(self.r2[k], loc.model.n_joints))))
            if len(hyps) >= loc.n_hypotheses:
                break
        inside = order[self.r2[order] <= loc.region_threshold]
        g_in, first = np.unique(self.face[inside], return_index=True)
        k_in = inside[first]
        pts = np.zeros((len(k_in), 3))
        for j, k in enumerate(k_in):
            bi = ix.face_body[self.face[k]]
            pts[j] = loc._X[bi, :3, :3] @ p_B[k] + loc._X[bi, :3, 3]
        region = Region(pts, [str(x) for x in loc._link_names[g_in]], ix.face_id[g_in],
                        len(g_in), False, loc.region_threshold,
                        bodies=[loc.model.bodies[ix.bodies[b]].name for b in ix.face_body[g_in]])
        links = loc._link_names[self.face]
        for h in hyps:
            h.confidence = float(np.mean(links == h.link))
        obs = {}
        for bi, k in enumerate(ix.bodies):
            for lk in loc.model.bodies[k].links:
                obs[lk] = observability(int(loc._rank[bi]))
        return Estimate(True, stat, loc.detect_threshold, hyps[0], hyps, region, obs,
                        {"nnls_solves": float(self.P), "particles": float(self.P)})
