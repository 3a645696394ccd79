"""Sweeps over configs × seeds on Ray Tune (``touchloc sweep``; needs the ``sweep`` extra).

Every (config, seed) pair is one Ray Tune trial that runs one :func:`touchloc.training.train.train`
run into a run directory of its own, ``<out>/runs/<Env>-<algo>[-<key>=<value>...]-s<seed>``.
Ray runs the trials on a local Ray (one trial per ``n_envs`` CPUs) or, given ``address``, on a
running Ray cluster: the same call, no code change (every node needs touchloc installed, and
``out`` should be a filesystem every node sees, else each run directory stays on its node).
``<out>/summary.json`` lists every trial's config, seed, final evaluation success, final
evaluation return and run directory; :func:`table` groups it by config for ``touchloc compare``,
and :func:`learning_curves` / :func:`plot_curves` draw each config's evaluations over training
(mean and range over its seeds: the ablation's figure). :func:`heldout` evaluates every
trial's final model on the same held-out episodes (``touchloc compare DIR --heldout N``), the
figure to report: a run's own evaluations are few and on the seeds it was selected by.

Ray is imported inside :func:`run_sweep` only: the core package and ``touchloc --help`` never
load it. ``localization`` may be swept like a config key (``{"localization": [...]}``): it is
the env's option, not an algorithm's.
"""

from __future__ import annotations

import itertools
import json
import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from touchloc.training import config as cfgmod
from touchloc.training.stats import wilson

SUMMARY = "summary.json"
#: swept keys that go to the env rather than the algorithm
ENV_KEYS = ("localization",)


def grid(sets: Mapping[str, Sequence[Any]] | None) -> list[dict[str, Any]]:
    """Every combination of the swept values, in the order given: ``{"a": [1, 2], "b": [3]}``
    -> ``[{"a": 1, "b": 3}, {"a": 2, "b": 3}]``; no key: one empty config."""
    sets = dict(sets or {})
    for key, values in sets.items():
        if not isinstance(values, Sequence) or isinstance(values, str) or not values:
            raise ValueError(f"swept key {key!r} needs a non-empty list of values, got {values!r}")
    keys = list(sets)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(sets[k] for k in keys))]


def run_name(env_id: str, algo: str, config: Mapping[str, Any], seed: int) -> str:
    """A trial's run directory name: ``<Env>-<algo>[-<key>=<value>...]-s<seed>``, file-name
    safe."""
    parts = [cfgmod.env_short_name(env_id), algo.lower()]
    parts += [f"{k}={v}" for k, v in config.items()]
    parts.append(f"s{seed}")
    return re.sub(r"[^A-Za-z0-9_.=+-]", "_", "-".join(parts))


def check(env_id: str, algo: str, sets: Mapping[str, Sequence[Any]] | None,
          seeds: Sequence[int], timesteps: int, config: str | Path | None | bool = True) -> None:
    """Raise ``ValueError`` (a :class:`~touchloc.training.config.ConfigError`) naming the
    problem if a trial of this sweep could not start: unknown algo, config key or
    localization, no seed, bad budget. Runs before Ray starts."""
    if not seeds:
        raise ValueError("a sweep needs at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds repeat: {list(seeds)}")
    if int(timesteps) < 1:
        raise ValueError(f"timesteps must be at least 1, got {timesteps}")
    if config is True:
        config = cfgmod.default_config_path(env_id, algo)
    base = cfgmod.load(config or None, algo, env_id)
    for trial in grid(sets):
        loc = trial.get("localization")
        if loc is not None and loc not in cfgmod.LOCALIZATIONS:
            raise ValueError(f"unknown localization {loc!r}; choose from "
                             f"{', '.join(cfgmod.LOCALIZATIONS)}")
        overrides = {k: v for k, v in trial.items() if k not in ENV_KEYS}
        if overrides:
            cfgmod.resolve({**base.as_yaml_dict(), **overrides}, algo, env_id,
                           f"{base.source} + --set")


def check_address(address: str, timeout: float = 5.0) -> None:
    """Raise ``ValueError`` naming ``address`` (``host:port`` or ``ray://host:port``) if nothing
    accepts a connection there: ``ray.init`` would retry for minutes. ``"auto"`` (and other
    forms without a port) are left to Ray."""
    import socket

    host, sep, port = address.split("://", 1)[-1].rpartition(":")
    if not sep or not host or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ValueError(f"no Ray cluster answers at {address} ({exc}); start one with "
                         f"'ray start --head', or leave out --address for a local Ray") from None


def _trial(params: dict[str, Any], job: dict[str, Any]) -> dict[str, Any]:
    """One Ray Tune trial: one training run; returns its final evaluation."""
    from touchloc.training.train import train

    config = dict(params["config"])
    localization = config.pop("localization", None)
    out = Path(job["out"]) / "runs" / run_name(job["env"], job["algo"], params["config"],
                                               params["seed"])
    t0 = time.perf_counter()
    run = train(job["env"], job["algo"], config=job["config_path"], timesteps=job["timesteps"],
                seed=params["seed"], out=out, n_envs=job["n_envs"], localization=localization,
                overrides=config or None, eval_freq=job["eval_freq"],
                eval_episodes=job["eval_episodes"], checkpoint_freq=0, progress=False,
                tensorboard=False, imitation=job["imitation"], log=lambda _m: None)
    m = json.loads((Path(run) / "metrics.json").read_text())
    return {"final_success": m.get("final_eval_success_rate"),
            "final_mean_reward": m.get("final_eval_mean_reward"),
            "timesteps": m["timesteps"], "steps_per_s": m["steps_per_s"],
            "eval_episodes": job["eval_episodes"], "run_dir": str(Path(run).resolve()),
            "trial_wall_s": round(time.perf_counter() - t0, 1)}


def run_sweep(
    env_id: str,
    algo: str,
    seeds: Sequence[int],
    sets: Mapping[str, Sequence[Any]] | None,
    timesteps: int,
    out: str | Path,
    address: str | None = None,
    config: str | Path | None | bool = True,
    n_envs: int = 1,
    num_cpus: int | None = None,
    eval_episodes: int = 20,
    eval_freq: int | None = None,
    imitation: bool | None = False,
    max_concurrent: int | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run every (config, seed) of ``grid(sets)`` × ``seeds`` as a Ray Tune trial of
    ``timesteps`` env steps; write and return ``<out>/summary.json``'s content.

    ``address``: a running Ray cluster (``ray start --head`` prints it; ``"auto"`` finds a
    local one), None: start a local Ray with ``num_cpus`` CPUs (default: all). ``n_envs``: envs
    (and CPUs) per trial. ``eval_freq`` (default ``timesteps``: one evaluation, at the end) and
    ``eval_episodes`` give each run its final success. ``imitation`` as in
    :func:`~touchloc.training.train.train` (default False: no behaviour cloning).
    ``max_concurrent``: at most this many trials at once (default: as many as the CPUs hold).
    A trial that fails is listed with its error, and the others still run.
    """
    import os

    seeds = [int(s) for s in seeds]
    check(env_id, algo, sets, seeds, timesteps, config)
    if address:
        check_address(address)
    # Tune's progress tables and per-trial loggers: the summary and the run directories say it
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    # Ray would report usage statistics to its makers over the network: not from here
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray
    from ray import tune

    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    log = log or (lambda _m: None)
    config_path = cfgmod.default_config_path(env_id, algo) if config is True else config
    job = {"env": env_id, "algo": algo.lower(), "timesteps": int(timesteps), "out": str(out),
           "config_path": str(config_path) if config_path else None, "n_envs": int(n_envs),
           "eval_episodes": int(eval_episodes), "eval_freq": int(eval_freq or timesteps),
           "imitation": imitation}
    configs = grid(sets)
    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, log_to_driver=False, logging_level="ERROR")
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
                     logging_level="ERROR")
    log(f"touchloc sweep: {len(configs)} config(s) x {len(seeds)} seed(s) = "
        f"{len(configs) * len(seeds)} trials on Ray {ray.cluster_resources().get('CPU', 0):.0f} "
        f"CPUs ({address or 'local'})")
    t0 = time.perf_counter()
    try:
        trainable = tune.with_resources(tune.with_parameters(_trial, job=job),
                                        {"cpu": int(n_envs)})
        space = {"config": tune.grid_search(configs), "seed": tune.grid_search(seeds)}
        tuner = tune.Tuner(
            trainable,
            param_space=space,
            tune_config=tune.TuneConfig(max_concurrent_trials=max_concurrent, reuse_actors=True),
            run_config=tune.RunConfig(name="tune", storage_path=str(out / "ray"), verbose=0),
        )
        results = tuner.fit()
        trials = []
        for r in results:
            cfg = r.config or {}
            row = {"config": dict(cfg.get("config", {})), "seed": cfg.get("seed")}
            metrics = r.metrics or {}
            if r.error is not None:
                lines = [ln for ln in str(r.error).splitlines() if ln.strip()]
                row.update(status="error", error=lines[-1].strip() if lines else repr(r.error))
            else:
                row["status"] = "ok"
            for key in ("final_success", "final_mean_reward", "timesteps", "steps_per_s",
                        "eval_episodes", "run_dir", "trial_wall_s"):
                row[key] = metrics.get(key)
            if row["run_dir"] is None:
                row["run_dir"] = str(out / "runs" / run_name(env_id, algo, row["config"],
                                                             row["seed"]))
            trials.append(row)
    finally:
        if started_here:
            ray.shutdown()
    order = {run_name(env_id, algo, c, s): i
             for i, (c, s) in enumerate(itertools.product(configs, seeds))}
    trials.sort(key=lambda t: order.get(run_name(env_id, algo, t["config"], t["seed"]), 0))
    summary = {"env": env_id, "algo": algo.lower(), "timesteps": int(timesteps),
               "seeds": seeds, "sets": {k: list(v) for k, v in (sets or {}).items()},
               "config_file": job["config_path"], "n_envs": int(n_envs),
               "address": address, "wall_s": round(time.perf_counter() - t0, 1),
               "trials": trials}
    (out / SUMMARY).write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def load_summary(path: str | Path) -> dict[str, Any]:
    """A sweep's ``summary.json`` (``path``: the sweep directory or the file); a
    ``FileNotFoundError`` naming it if there is none."""
    path = Path(path)
    file = path / SUMMARY if path.is_dir() else path
    if not file.is_file():
        raise FileNotFoundError(f"no sweep summary at {file} (touchloc sweep --out writes it)")
    return json.loads(file.read_text())


def table(summary: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per swept config: its seeds, final success per seed, their mean, and the
    success over all its seeds' final evaluation episodes pooled, with its 95 % Wilson
    interval (trials that failed are counted in ``errors``, not in the rates)."""
    rows: dict[str, dict[str, Any]] = {}
    for t in summary["trials"]:
        key = json.dumps(t["config"], sort_keys=True)
        row = rows.setdefault(key, {"config": t["config"], "seeds": [], "success": [],
                                    "reward": [], "errors": 0, "k": 0, "n": 0})
        if t.get("status") != "ok" or t.get("final_success") is None:
            row["errors"] += t.get("status") != "ok"
            continue
        row["seeds"].append(t["seed"])
        row["success"].append(t["final_success"])
        row["reward"].append(t["final_mean_reward"])
        n = int(t.get("eval_episodes") or 0)
        row["k"] += round(t["final_success"] * n)
        row["n"] += n
    out = []
    for row in rows.values():
        k, n = row.pop("k"), row.pop("n")
        s = row["success"]
        row["mean_success"] = sum(s) / len(s) if s else math.nan
        row["mean_reward"] = sum(row["reward"]) / len(s) if s else math.nan
        row["pooled_success"] = k / n if n else math.nan
        row["pooled_ci95"] = list(wilson(k, n))
        row["pooled_episodes"] = n
        out.append(row)
    return out


def _config_label(config: Mapping[str, Any]) -> str:
    """A swept config as a table cell: ``key=value, ...``, or ``(base)`` for none."""
    return ", ".join(f"{k}={v}" for k, v in config.items()) or "(base)"


def _pooled_cell(row: Mapping[str, Any]) -> str:
    """A row's pooled success with its 95 % Wilson interval and episode count."""
    if math.isnan(row["pooled_success"]):
        return "—"
    lo, hi = row["pooled_ci95"]
    return (f"{100 * row['pooled_success']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] "
            f"(n {row['pooled_episodes']})")


def markdown(summary: Mapping[str, Any]) -> str:
    """:func:`table` as a markdown table."""
    lines = [f"Sweep: {summary['env']} {summary['algo'].upper()}, {summary['timesteps']} "
             f"steps per trial, seeds {summary['seeds']}; final evaluation of each run",
             "",
             "| config | seeds | final success per seed | mean | pooled (95 % CI) | "
             "mean return | errors |",
             "|---|---|---|---|---|---|---|"]
    for r in table(summary):
        cfg = _config_label(r["config"])
        per = " / ".join(f"{100 * x:.0f} %" for x in r["success"]) or "—"
        pooled = _pooled_cell(r)
        mean = "—" if math.isnan(r["mean_success"]) else f"{100 * r['mean_success']:.1f} %"
        ret = "—" if math.isnan(r["mean_reward"]) else f"{r['mean_reward']:.2f}"
        lines.append(f"| {cfg} | {len(r['seeds'])} | {per} | {mean} | {pooled} | {ret} | "
                     f"{r['errors']} |")
    return "\n".join(lines) + "\n"


def learning_curves(summary: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per swept config, the evaluations its seeds' runs made during training (each run's
    ``metrics.json``): ``timesteps`` (k,) env steps at which every seed evaluated,
    ``success`` (seeds, k) success rates, and their ``mean``, ``low`` and ``high`` over seeds
    (k,); a step some seed did not evaluate at is left out. Runs that failed or left no
    ``metrics.json`` are not in the curve (``missing`` counts them)."""
    import numpy as np

    groups: dict[str, dict[str, Any]] = {}
    for t in summary["trials"]:
        key = json.dumps(t["config"], sort_keys=True)
        g = groups.setdefault(key, {"config": t["config"], "runs": [], "missing": 0})
        metrics = Path(t.get("run_dir") or "") / "metrics.json"
        if t.get("status") != "ok" or not metrics.is_file():
            g["missing"] += 1
            continue
        m = json.loads(metrics.read_text())
        g["runs"].append((t["seed"], m.get("eval_timesteps", []), m.get("eval_success_rate", [])))
    out = []
    for g in groups.values():
        runs = g.pop("runs")
        common = sorted(set.intersection(*(set(r[1]) for r in runs))) if runs else []
        succ = np.array([[dict(zip(r[1], r[2]))[x] for x in common] for r in runs], float)
        succ = succ.reshape(len(runs), len(common))
        g.update(seeds=[r[0] for r in runs], timesteps=common, success=succ,
                 mean=succ.mean(0) if runs else np.zeros(0),
                 low=succ.min(0) if runs else np.zeros(0),
                 high=succ.max(0) if runs else np.zeros(0))
        out.append(g)
    return out


def plot_curves(summary: Mapping[str, Any], path: str | Path,
                references: Mapping[str, float] | None = None) -> Path:
    """:func:`learning_curves` in one figure: per config its seeds' mean evaluation success
    over training, the band their range; ``references`` (label → success rate, e.g. a
    scripted baseline's) as dashed lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for i, c in enumerate(learning_curves(summary)):
        label = ", ".join(f"{k}={v}" for k, v in c["config"].items()) or "(base)"
        x = c["timesteps"]
        ax.plot(x, c["mean"], "o-", color=f"C{i}", label=f"{label} ({len(c['seeds'])} seeds)")
        ax.fill_between(x, c["low"], c["high"], color=f"C{i}", alpha=0.2)
    for j, (name, rate) in enumerate((references or {}).items()):
        ax.axhline(rate, color=f"C{7 + j}", ls="--", lw=1, label=name)
    ax.set(xlabel="training env steps", ylabel="evaluation success rate", ylim=(-0.02, 1.02),
           title=f"{summary['env']} {summary['algo'].upper()}: mean and range over seeds")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def heldout_path(run_dir: str | Path, episodes: int, seed: int) -> Path:
    """Where :func:`heldout` keeps a run's held-out evaluation (``touchloc evaluate --json``'s
    content): ``<run>/heldout-s<seed>-n<episodes>.json``."""
    return Path(run_dir) / f"heldout-s{int(seed)}-n{int(episodes)}.json"


def heldout(summary: Mapping[str, Any], episodes: int, seed: int,
            progress: bool = True) -> list[dict[str, Any]]:
    """Every ok trial's final model on episodes ``seed`` … ``seed + episodes - 1`` (the same
    for every trial; a file from an earlier call, :func:`heldout_path`, is reused), grouped
    by config: per seed its success, and the success over all its seeds' episodes pooled
    with its 95 % Wilson interval."""
    from touchloc.training.evaluate import evaluate
    from touchloc.training.policy import load_policy

    rows: dict[str, dict[str, Any]] = {}
    for t in summary["trials"]:
        key = json.dumps(t["config"], sort_keys=True)
        row = rows.setdefault(key, {"config": t["config"], "seeds": [], "success": [],
                                    "k": 0, "n": 0, "outcomes": {}})
        if t.get("status") != "ok" or not t.get("run_dir"):
            continue
        path = heldout_path(t["run_dir"], episodes, seed)
        if path.is_file():
            res = json.loads(path.read_text())
        else:
            policy = load_policy(t["run_dir"])
            res = evaluate(policy.env_id, policy, episodes, seed, progress=progress,
                           name=policy.name, **policy.env_kwargs)
            path.write_text(json.dumps(res, indent=2) + "\n")
        wins = sum(o == "success" for o in res["outcomes"])
        row["seeds"].append(t["seed"])
        row["success"].append(wins / len(res["outcomes"]))
        row["outcomes"][t["seed"]] = res["outcomes"]
        row["k"] += wins
        row["n"] += len(res["outcomes"])
    out = []
    for row in rows.values():
        k, n = row.pop("k"), row.pop("n")
        row["pooled_success"] = k / n if n else math.nan
        row["pooled_ci95"] = list(wilson(k, n))
        row["pooled_episodes"] = n
        out.append(row)
    return out


def heldout_baselines(summary: Mapping[str, Any], names: Sequence[str], episodes: int,
                      seed: int, out: str | Path, progress: bool = True) -> list[dict[str, Any]]:
    """Scripted baselines on :func:`heldout`'s episodes of the sweep's env, each under the
    localization it is meant for, as rows like :func:`heldout`'s (config
    ``{"baseline": name}``); kept in ``out/heldout-<name>-s<seed>-n<episodes>.json``."""
    from touchloc.training.baselines import BASELINES
    from touchloc.training.evaluate import baseline_factory, evaluate

    rows = []
    for name in names:
        if name not in BASELINES:
            raise ValueError(f"unknown baseline {name!r}; baselines are {sorted(BASELINES)}")
        path = Path(out) / f"heldout-{name}-s{int(seed)}-n{int(episodes)}.json"
        if path.is_file():
            res = json.loads(path.read_text())
        else:
            res = evaluate(summary["env"], baseline_factory(name), episodes, seed,
                           progress=progress, name=name,
                           localization=BASELINES[name].localization)
            path.write_text(json.dumps(res, indent=2) + "\n")
        k, n = sum(o == "success" for o in res["outcomes"]), len(res["outcomes"])
        rows.append({"config": {"baseline": name}, "seeds": ["-"], "success": [k / n],
                     "outcomes": {"-": res["outcomes"]}, "pooled_success": k / n,
                     "pooled_ci95": list(wilson(k, n)), "pooled_episodes": n})
    return rows


def heldout_markdown(summary: Mapping[str, Any], rows: Sequence[Mapping[str, Any]],
                     episodes: int, seed: int) -> str:
    """:func:`heldout`'s rows as a markdown table."""
    lines = [f"Held out: {summary['env']} {summary['algo'].upper()}, each run's final model on "
             f"episodes {seed}–{seed + episodes - 1}",
             "",
             "| config | seeds | success per seed | pooled (95 % CI) |",
             "|---|---|---|---|"]
    for r in rows:
        cfg = _config_label(r["config"])
        per = " / ".join(f"{100 * x:.1f} %" for x in r["success"]) or "—"
        pooled = _pooled_cell(r)
        lines.append(f"| {cfg} | {len(r['seeds'])} | {per} | {pooled} |")
    return "\n".join(lines) + "\n"
