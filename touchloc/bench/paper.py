"""The planar experiment of Ralph & Pai §4, Table 1 and Fig. 2.

A 1 N inward force hits a random feature among f3…f6 of the planar arm at a uniformly random
position; q2, q3 are uniform in [0, 2π]; noise of fixed relative norm
``||τ_d − τ_ideal|| / ||τ_d||`` with uniformly distributed direction is added. Two modes:

- ``paper``: the paper's procedure — unconstrained least squares on each feature's two
  parameters (λ1 normal force, λ2 moment), then the filters C1 (λ1 ≤ 0, force pushes in) and
  C2 (0 ≤ λ2/λ1 ≤ face length), ranked by the residual ``proj_i``.
- ``constrained``: the same hypotheses fitted under the constraints, as NNLS over the face's
  end-point generators (C1 and C2 become β ≥ 0).

Misclassification counts a wrong feature (or no admissible one); localization error is
``|d_est − d_true|`` along the face, reported as the share within 5 % of the link length.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from touchloc.localize.kinematics import forward_kinematics, wrench_to_torque
from touchloc.localize.model import RobotModel
from touchloc.localize.nnls import solve_batch

NOISE_LEVELS = (0.01, 0.02, 0.05, 0.10, 0.15, 0.20, 0.25, 0.30)
MODES = ("paper", "constrained")
# Table 1 (misclassification %) and Fig. 2 (within 5 %, read from the text) of the paper
PAPER = {
    "misclassification_pct": [0.02, 0.04, 0.11, 0.39, 0.70, 0.98, 1.39, 1.71],
    "within5_pct": [98.6, 91.7, 72.3, None, None, None, None, None],
}


def planar_setup():
    """The shipped planar arm: model, and per feature (link body index, start, end, normal)."""
    from touchloc.meshes import urdf_path
    from touchloc.meshes.generate import PLANAR_LINK_LENGTH, planar_features

    model = RobotModel.from_urdf(urdf_path("planar"))
    feats = planar_features()
    return model, feats, PLANAR_LINK_LENGTH


def noisy(tau: np.ndarray, rel: float, rng: np.random.Generator) -> np.ndarray:
    """τ_ideal (B, n) plus noise ``e`` with uniform direction and ``||e|| / ||τ + e|| = rel``."""
    u = rng.normal(size=tau.shape)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    if rel == 0:
        return tau.copy()
    a = 1.0 / rel**2 - 1.0
    tu = np.einsum("bi,bi->b", tau, u)
    tt = np.einsum("bi,bi->b", tau, tau)
    s = (tu + np.sqrt(tu**2 + a * tt)) / a
    return tau + s[:, None] * u


def run_trials(trials: int, noise: float, seed: int, model=None, feats=None, L=1.0) -> dict:
    """One noise level: per mode, predicted feature (B,), position error (B,) m, truth."""
    if model is None:
        model, feats, L = planar_setup()
    rng = np.random.default_rng(seed)
    chain = model.chain
    roots = [model.body_index(f["link"]) for f in feats]
    root_link = [model.bodies[k].root for k in roots]
    q = rng.uniform(0.0, 2.0 * np.pi, size=(trials, chain.n_joints))
    A = wrench_to_torque(chain, forward_kinematics(chain, q))  # (B, L, n, 6)
    true_f = rng.integers(2, 6, size=trials)  # f3..f6 (0-based 2..5)
    lengths = np.array([np.linalg.norm(f["end"] - f["start"]) for f in feats])
    d_true = rng.uniform(0.0, 1.0, size=trials) * lengths[true_f]
    nu = np.array([(f["end"] - f["start"]) / np.linalg.norm(f["end"] - f["start"]) for f in feats])
    eta = np.array([f["normal"] for f in feats])
    start = np.array([f["start"] for f in feats])
    p_L = start[true_f] + d_true[:, None] * nu[true_f]
    f_L = -eta[true_f]  # 1 N, inward
    w = np.concatenate([f_L, np.cross(p_L, f_L)], axis=1)
    A_true = A[np.arange(trials), np.asarray(root_link)[true_f]]
    tau = noisy(np.einsum("bij,bj->bi", A_true, w), noise, rng)

    res = {m: np.full((trials, len(feats)), np.inf) for m in MODES}
    dest = {m: np.zeros((trials, len(feats))) for m in MODES}
    for j, f in enumerate(feats):
        Ak = A[:, root_link[j]]  # (B, n, 6)
        # paper parameters: λ1 (η, 0) + λ2 (0, ν × η)
        P = np.stack([np.r_[eta[j], 0, 0, 0], np.r_[0, 0, 0, np.cross(nu[j], eta[j])]], axis=1)
        C = Ak @ P  # (B, n, 2)
        lam = np.einsum("bij,bj->bi", np.linalg.pinv(C), tau)
        r = np.linalg.norm(tau - np.einsum("bij,bj->bi", C, lam), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = lam[:, 1] / lam[:, 0]
        ok = (lam[:, 0] < 0) & (d >= 0) & (d <= lengths[j])
        res["paper"][:, j] = np.where(ok, r, np.inf)
        dest["paper"][:, j] = np.where(ok, d, np.nan)
        # constrained: β ≥ 0 on the end-point generators (−η, v × −η)
        ends = np.stack([f["start"], f["end"]])
        G = np.concatenate([np.tile(-eta[j], (2, 1)), np.cross(ends, -eta[j])], axis=1)  # (2, 6)
        Cc = np.ascontiguousarray(Ak @ G.T)  # (B, n, 2)
        beta = np.zeros((trials, 2))
        r2 = np.zeros(trials)
        for b in range(trials):  # one NNLS kernel call per trial: b differs per trial
            bb, rr = solve_batch(Cc[b : b + 1], tau[b])
            beta[b], r2[b] = bb[0], rr[0]
        s = beta.sum(axis=1)
        res["constrained"][:, j] = np.sqrt(r2)
        frac = np.where(s > 0, beta[:, 1] / np.where(s > 0, s, 1), 0.5)
        dest["constrained"][:, j] = frac * lengths[j]
    out = {}
    for m in MODES:
        pred = np.argmin(res[m], axis=1)
        none = ~np.isfinite(res[m].min(axis=1))
        pred = np.where(none, -1, pred)
        correct = pred == true_f
        err = np.abs(dest[m][np.arange(trials), np.maximum(pred, 0)] - d_true)
        out[m] = {"pred": pred, "correct": correct, "err": np.where(correct, err, np.nan)}
    out["true"] = true_f
    out["d_true"] = d_true
    return out


def summarize(out: dict, L: float) -> dict:
    """Misclassification %, within-5 %-of-L %, within-5 %-of-true-position % per mode."""
    s = {}
    # contacts within 0.1 L of a joint: at link 3's proximal end |τ3| is about the noise and a
    # link-2 hypothesis fits τ1, τ2 exactly (2 equations, 2 unknowns), and likewise link 2's
    # ends against links 1 and 3: no classifier can separate those from τ alone.
    t, d = out["true"], out["d_true"] / L
    near = (d < 0.1) | ((t < 4) & (d > 0.9))
    for m in MODES:
        c = out[m]["correct"]
        e = out[m]["err"][c]
        rel = e / np.maximum(out["d_true"][c], 1e-12)
        s[m] = {
            "misclassification_pct": 100.0 * (1.0 - c.mean()),
            "within5_pct": 100.0 * float(np.mean(e <= 0.05 * L)) if e.size else 0.0,
            "within5_of_true_pct": 100.0 * float(np.mean(rel <= 0.05)) if e.size else 0.0,
            "err_median": float(np.median(e)) if e.size else float("nan"),
            "misclassified_near_joint_pct": 100.0 * float(np.mean(near[~c])) if (~c).any() else 0.0,
            "no_admissible_pct": 100.0 * float(np.mean(out[m]["pred"] < 0)),
        }
    return s


@dataclass
class PaperResult:
    """``bench paper``'s results: per noise level and mode, the summary of :func:`summarize`,
    and the position errors of the correctly classified trials (fractions of the link length)."""

    noise: list[float]
    trials: int
    seed: int
    rows: list[dict]  # per noise level: {mode: summarize()'s dict}
    errors: dict[str, list[np.ndarray]]  # mode -> per noise level, errors / L

    def as_dict(self) -> dict:
        """The results as JSON data, the paper's own figures beside them."""
        return {
            "noise": list(self.noise),
            "trials": self.trials,
            "seed": self.seed,
            "modes": {m: {k: [r[m][k] for r in self.rows] for k in self.rows[0][m]}
                      for m in MODES},
            "paper": {"noise": list(NOISE_LEVELS), **PAPER},
        }


def run(trials: int = 20000, noise=NOISE_LEVELS, seed: int = 0, progress: bool = True,
        plot: str | Path | None = None) -> PaperResult:
    """Both modes at every relative noise level (level ``i`` seeded ``seed + i``); ``plot``:
    write the cumulative error distribution (Fig. 2 analogue) there."""
    from tqdm import tqdm

    if int(trials) < 1:
        raise ValueError(f"trials must be at least 1, got {trials}")
    model, feats, L = planar_setup()
    rows, errs = [], {m: [] for m in MODES}
    for i, lvl in enumerate(tqdm(list(noise), desc="noise levels", leave=False,
                                 disable=not progress)):
        out = run_trials(int(trials), lvl, seed + i, model, feats, L)
        rows.append(summarize(out, L))
        for m in MODES:
            errs[m].append(out[m]["err"][out[m]["correct"]] / L)
    if plot is not None:
        plot_cdf(plot, list(noise), errs)
    return PaperResult(list(noise), int(trials), seed, rows, errs)


def plot_cdf(path: str | Path, levels, errs) -> None:
    """PNG of the cumulative localization error per mode, one curve per noise level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(MODES), figsize=(11, 4), sharey=True)
    for ax, m in zip(axes, MODES):
        for lvl, e in zip(levels, errs[m]):
            if e.size:
                xs = np.sort(e)
                ax.plot(xs, np.arange(1, xs.size + 1) / xs.size, label=f"{lvl:.2f}")
        ax.axvline(0.05, color="k", lw=0.8, ls="--")
        ax.set_xlim(0, 0.3)
        ax.set_xlabel("localization error / link length")
        ax.set_title(f"mode: {m}")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction of correctly classified contacts")
    axes[-1].legend(title="relative noise", fontsize=8)
    fig.suptitle("Cumulative localization error (Ralph & Pai Fig. 2 analogue)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
