"""The Localizer: detect a contact from τ and name where it is, with its uncertainty."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from touchloc.localize.checks import as_vector
from touchloc.localize.contact import ContactModel, corner_weights, face_generators
from touchloc.localize.detect import noise_cholesky, threshold
from touchloc.localize.model import RobotModel
from touchloc.localize.solver import contact_points, fit_features, reduce, wrenches

STRATEGIES = ("brute-force",)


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
    their body; ``count`` counts all such faces even when the arrays are capped (truncated).
    """

    points: np.ndarray
    links: list[str]
    faces: np.ndarray
    count: int
    truncated: bool
    threshold: float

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

    def contains(self, link: str, p_W: np.ndarray, tol: float = 0.0) -> bool:
        """Is world point ``p_W`` on ``link`` within ``tol`` m of a region point?"""
        sel = [i for i, lk in enumerate(self.links) if lk == link]
        if not sel:
            return False
        d = np.linalg.norm(self.points[sel] - np.asarray(p_W), axis=1)
        return bool(d.min() <= tol)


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


class Localizer:
    """Localize single contacts on a :class:`RobotModel` from joint torques.

    friction: Coulomb μ (0 for frictionless contacts); noise_std: torque noise (N·m, scalar,
    per joint, or covariance); strategy: 'brute-force' (every face); contact: override the
    contact model ('frictionless' | 'friction' | 'soft'); false_alarm_rate: of the detector;
    confidence: coverage level of ``est.region``.
    """

    def __init__(
        self,
        model: RobotModel,
        friction: float = 0.5,
        noise_std: float | np.ndarray = 0.05,
        strategy: str = "brute-force",
        contact: str | None = None,
        cone_edges: int = 8,
        torsion: float = 0.01,
        false_alarm_rate: float = 1e-6,
        confidence: float = 0.95,
        n_hypotheses: int = 10,
        max_region: int = 5000,
    ) -> None:
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
        if not 0.0 < confidence < 1.0:
            raise ValueError(f"confidence must be in (0, 1), got {confidence}")
        kind = contact or ("frictionless" if friction == 0 else "friction")
        self.model = model
        self.contact = ContactModel(kind=kind, mu=friction if friction else 0.5, edges=cone_edges,
                                    torsion=torsion)
        self.strategy = strategy
        self.L = noise_cholesky(noise_std, model.n_joints)
        self.false_alarm_rate = false_alarm_rate
        self.confidence = confidence
        self.n_hypotheses = n_hypotheses
        self.max_region = max_region
        self.generators = [face_generators(b.triangles, b.normals, self.contact)
                           for b in model.bodies]
        n = model.n_joints
        self.detect_threshold = threshold(n, false_alarm_rate)
        self.region_threshold = float(chi2.ppf(confidence, n))

    def localize(self, q: np.ndarray, tau: np.ndarray, force: bool = False) -> Estimate:
        """Detect and localize from joint positions ``q`` (n,) and disturbance ``tau`` (n,) N·m.

        With ``force`` the contact is localized even when the detector does not fire.
        """
        t0 = time.perf_counter()
        n = self.model.n_joints
        q = as_vector(q, "q", n)
        tau = as_vector(tau, "tau", n)
        tw = np.linalg.solve(self.L, tau)
        stat = float(tw @ tw)
        detected = stat > self.detect_threshold
        empty = Region(np.zeros((0, 3)), [], np.zeros(0, dtype=np.int64), 0, False,
                       self.region_threshold)
        if not (detected or force):
            return Estimate(False, stat, self.detect_threshold, None, [], empty, {},
                            {"time_ms": 1e3 * (time.perf_counter() - t0)})
        X_WB, A = self.model.body_poses(q)
        fits = []
        obs = {}
        solves = 0
        for k, body in enumerate(self.model.bodies):
            red = reduce(np.linalg.solve(self.L, A[k]), tw)
            beta, r2 = fit_features(red, self.generators[k])
            solves += len(r2)
            fits.append((beta, r2, red.rank))
            for lk in body.links:
                obs[lk] = _observability(red.rank)
        all_r2 = np.concatenate([f[1] for f in fits])
        owner = np.concatenate([np.full(len(f[1]), k) for k, f in enumerate(fits)])
        local = np.concatenate([np.arange(len(f[1])) for f in fits])
        order = np.argsort(all_r2, kind="stable")
        best_r2 = all_r2[order[0]]
        # exact ties: the same wrench explained by faces further along its line of action.
        # The contact is where the line enters the surface first (DESIGN §3).
        band = best_r2 + 1e-11 * max(stat, 1e-300) + 1e-15
        n_tie = int(np.searchsorted(all_r2[order], band, side="right"))
        top = list(order[: max(self.n_hypotheses, n_tie)])
        hyps = [self._hypothesis(owner[i], local[i], fits, X_WB, all_r2[i]) for i in top]
        if n_tie > 1:
            ties = hyps[:n_tie]
            f_dir = ties[0].force_world / max(np.linalg.norm(ties[0].force_world), 1e-300)
            s = np.array([h.point_world @ f_dir for h in ties])
            # coplanar neighbours meet the line at the same point: then the better fit wins
            near = np.flatnonzero(s <= s.min() + 1e-6)
            first = int(near[np.argmin([ties[i].residual for i in near])])
            hyps.insert(0, hyps.pop(first))
        hyps = hyps[: self.n_hypotheses]
        # link confidence: area-weighted likelihood over every face
        w = np.exp(-0.5 * (all_r2 - best_r2))
        w *= np.concatenate([b.areas for b in self.model.bodies])
        link_of = np.concatenate([np.asarray(b.links)[b.face_link] for b in self.model.bodies])
        total = w.sum()
        for h in hyps:
            h.confidence = float(w[link_of == h.link].sum() / total) if total > 0 else 0.0
        region = self._region(all_r2, owner, local, fits, X_WB)
        stats = {"time_ms": 1e3 * (time.perf_counter() - t0), "nnls_solves": float(solves),
                 "faces": float(len(all_r2))}
        return Estimate(bool(detected), stat, self.detect_threshold, hyps[0], hyps, region,
                        obs, stats)

    def _points(self, k: int, faces: np.ndarray, fits, X_WB: np.ndarray):
        body = self.model.bodies[k]
        beta, _, rank = fits[k]
        G = self.generators[k][faces]
        w = wrenches(G, beta[faces])
        cw = corner_weights(beta[faces], 3)
        p_B = contact_points(body.triangles[faces], body.normals[faces], w, cw, rank >= 6)
        R, t = X_WB[k, :3, :3], X_WB[k, :3, 3]
        return p_B @ R.T + t, w[:, :3] @ R.T, body.normals[faces] @ R.T

    def _hypothesis(self, k: int, face: int, fits, X_WB: np.ndarray, r2: float) -> Hypothesis:
        body = self.model.bodies[k]
        p, f, nrm = self._points(k, np.array([face]), fits, X_WB)
        return Hypothesis(
            link=body.links[body.face_link[face]],
            body=body.name,
            face=int(face),
            residual=float(r2),
            point_world=p[0],
            normal_world=nrm[0],
            force_world=f[0],
            p_value=float(chi2.sf(r2, self.model.n_joints)),
        )

    def _region(self, all_r2, owner, local, fits, X_WB) -> Region:
        inside = np.flatnonzero(all_r2 <= self.region_threshold)
        count = len(inside)
        inside = inside[np.argsort(all_r2[inside], kind="stable")][: self.max_region]
        pts, links, faces = [], [], []
        for k in np.unique(owner[inside]):
            sel = inside[owner[inside] == k]
            p, _, _ = self._points(int(k), local[sel], fits, X_WB)
            body = self.model.bodies[int(k)]
            pts.append(p)
            links += [body.links[body.face_link[f]] for f in local[sel]]
            faces.append(local[sel])
        P = np.concatenate(pts) if pts else np.zeros((0, 3))
        F = np.concatenate(faces) if faces else np.zeros(0, dtype=np.int64)
        return Region(P, links, F, count, count > len(inside), self.region_threshold)
