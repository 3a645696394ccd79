"""Trained policies behind the baselines' interface: ``act(obs) -> action`` and ``reset()``.

:class:`SB3Policy` loads a stable-baselines3 model and applies the observation statistics its
``VecNormalize`` saved, so a policy runs on a plain (unwrapped, unvectorized) env exactly as it did
in training. :func:`resolve_policy` accepts a run directory, a ``model.zip``, the name of a
shipped policy (``training/policies/<Env>-<algo>[-<localization>]``), or an rl_zoo3 run
(``logs/<algo>/<Env>_<n>/``, or its ``<Env>.zip``): the zoo saves its hyperparameters (the
``env_wrapper`` among them) and statistics in ``<run>/<Env>/``, which :func:`zoo_run` reads.
"""

from __future__ import annotations

import pickle
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from touchloc.training import config as cfgmod

STATS_NAMES = {"model.zip": "vecnormalize.pkl", "best_model.zip": "best_vecnormalize.pkl"}


def policies_dir() -> Path:
    """Where the shipped policies live (``touchloc.training/policies``)."""
    return Path(str(resources.files("touchloc.training"))) / "policies"


def shipped_policies(env_id: str | None = None) -> list[Path]:
    """Shipped policy directories, optionally only those trained on ``env_id``."""
    root = policies_dir()
    if not root.is_dir():
        return []
    found = sorted(p for p in root.iterdir() if (p / "model.zip").is_file())
    if env_id is None:
        return found
    return [p for p in found if _read_config(p).get("env") == env_id]


def default_policy(env_id: str) -> Path:
    """The shipped policy an env's demo and evaluation use by default (PPO, default sensing)."""
    short = cfgmod.env_short_name(env_id)
    for name in (f"{short}-ppo", f"{short}-sac"):
        if (policies_dir() / name / "model.zip").is_file():
            return policies_dir() / name
    found = shipped_policies(env_id)
    if not found:
        raise FileNotFoundError(f"no shipped policy for {env_id!r} in {policies_dir()}")
    return found[0]


def resolve_policy(spec: str | Path) -> Path:
    """A policy spec -> the path of its model file.

    ``spec`` is a model file, a run/policy directory, a shipped policy's name, an env id
    (its default shipped policy), or an rl_zoo3 run directory.
    """
    path = Path(spec)
    if path.is_file():
        return path
    if path.is_dir() and (path / "model.zip").is_file():
        return path / "model.zip"
    zoo = zoo_run(path)
    if zoo is not None:
        return zoo[0]
    shipped = policies_dir() / str(spec)
    if (shipped / "model.zip").is_file():
        return shipped / "model.zip"
    if "/" in str(spec) and not path.exists():
        try:
            return default_policy(str(spec)) / "model.zip"
        except FileNotFoundError:
            pass
    names = ", ".join(p.name for p in shipped_policies()) or "none"
    raise FileNotFoundError(f"no policy at {spec!r} (shipped policies: {names})")


def _read_config(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "config.yaml"
    return yaml.safe_load(path.read_text()) if path.is_file() else {}


class _ZooLoader(yaml.SafeLoader):
    """Safe YAML plus the one tag rl_zoo3 writes: its ``OrderedDict`` of [key, value] pairs."""


_ZooLoader.add_constructor(
    "tag:yaml.org,2002:python/object/apply:collections.OrderedDict",
    lambda loader, node: dict(loader.construct_sequence(node, deep=True)[0]),
)


def zoo_run(path: str | Path) -> tuple[Path, dict[str, Any], Path | None] | None:
    """An rl_zoo3 run (``logs/<algo>/<Env>_<n>/`` or a model file in it) as (model file,
    config in touchloc's run layout: ``algo``, ``env``, ``env_kwargs``, ``env_wrapper``,
    statistics file or None); None if ``path`` is not one."""
    path = Path(path)
    run = path.parent if path.suffix == ".zip" else path
    if not run.is_dir():
        return None
    for params in sorted(run.glob("*/config.yml")):
        saved = params.parent
        if not (saved / "args.yml").is_file():
            continue
        args = yaml.load((saved / "args.yml").read_text(), Loader=_ZooLoader) or {}
        hyper = yaml.load(params.read_text(), Loader=_ZooLoader) or {}
        if path.suffix == ".zip":
            model = path
        else:
            model = next((m for m in (run / f"{saved.name}.zip", run / "best_model.zip")
                          if m.is_file()), None)
            if model is None:
                return None
        config = {"algo": args.get("algo"), "env": args.get("env"),
                  "env_kwargs": dict(args.get("env_kwargs") or {}),
                  "env_wrapper": hyper.get("env_wrapper") or []}
        if isinstance(config["env_wrapper"], str | dict):
            config["env_wrapper"] = [config["env_wrapper"]]
        stats = saved / "vecnormalize.pkl"
        return model, config, stats if stats.is_file() else None
    return None


class SB3Policy:
    """A saved SB3 model plus its observation normalization, acting on raw observations."""

    def __init__(self, spec: str | Path, deterministic: bool = True) -> None:
        import torch

        from touchloc.training.config import algo_class

        self.path = resolve_policy(spec)
        self.config = _read_config(self.path.parent)
        zoo = None if self.config else zoo_run(self.path)
        if zoo is not None:
            self.config = zoo[1]
        algo = self.config.get("algo") or _guess_algo(self.path)
        torch.set_num_threads(1)  # an env-step-sized forward pass gains nothing from threads
        # schedules are not needed to act; skipping them avoids unpickling training-only objects
        custom = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0}
        self.model = algo_class(algo).load(str(self.path), device="cpu", custom_objects=custom)
        self.algo = algo
        self.deterministic = deterministic
        self.obs_rms = None
        # a policy trained inside an env wrapper acts through the same composition here
        from touchloc.training.residual import ADAPTERS

        self._adapter_specs = []
        for item in self.config.get("env_wrapper") or []:
            name, kwargs = next(iter(item.items())) if isinstance(item, dict) else (item, {})
            if name not in ADAPTERS:
                raise ValueError(f"{self.path}: trained inside env wrapper {name!r}, which "
                                 f"cannot be re-created around raw observations; known: "
                                 f"{sorted(ADAPTERS)}")
            self._adapter_specs.append((ADAPTERS[name], dict(kwargs or {})))
        self.adapters: list[Any] | None = None if self._adapter_specs else []
        stats = self.path.parent / STATS_NAMES.get(self.path.name, "vecnormalize.pkl")
        if zoo is not None:
            stats = zoo[2]
        if stats is not None and stats.is_file():
            with open(stats, "rb") as fh:
                vn = pickle.load(fh)  # VecNormalize without its venv: statistics only
            if vn.norm_obs:
                self.obs_rms, self.clip_obs, self.epsilon = vn.obs_rms, vn.clip_obs, vn.epsilon

    @property
    def name(self) -> str:
        """A short label: the policy (or rl_zoo3 run) directory's name."""
        return self.path.parent.name

    @property
    def env_id(self) -> str | None:
        """The env the policy was trained on, if its config says."""
        return self.config.get("env")

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The env kwargs of training (e.g. ``localization``)."""
        return dict(self.config.get("env_kwargs") or {})

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Apply the training-time observation statistics."""
        obs = np.asarray(obs, dtype=np.float32)
        if self.obs_rms is None:
            return obs
        z = (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    @property
    def obs_shape(self) -> tuple[int, ...]:
        """The shape of the raw env observation the policy acts on (the model's input minus
        what its adapters append)."""
        shape = tuple(self.model.observation_space.shape)
        extra = sum(cls.extra_dims(self.model.action_space.shape[0])
                    for cls, _ in self._adapter_specs)
        return (shape[0] - extra, *shape[1:])

    def bind(self, robot: Any) -> SB3Policy:
        """Attach the robot (``env.unwrapped.robot_info``) a wrapped policy's adapters need
        (e.g. the residual's base planner); a no-op for plain policies."""
        self.adapters = [cls(robot, **kw) for cls, kw in self._adapter_specs]
        return self

    def _ensure_adapters(self) -> list[Any]:
        if self.adapters is None:
            if not self.env_id:
                raise RuntimeError(f"{self.name}: call bind(env.unwrapped.robot_info) first")
            import gymnasium as gym

            import touchloc.envs  # noqa: F401

            env = gym.make(self.env_id, **self.env_kwargs)
            try:
                self.bind(env.unwrapped.robot_info)
            finally:
                env.close()
        return self.adapters

    def reset(self, info: dict[str, Any] | None = None) -> None:
        """Start of an episode (the MLP is stateless; a residual's base planner is not)."""
        for a in self._ensure_adapters():
            a.reset(info)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action for one raw observation."""
        adapters = self._ensure_adapters()
        for a in adapters:
            obs = a.observe(obs)
        action, _ = self.model.predict(self.normalize(obs), deterministic=self.deterministic)
        for a in reversed(adapters):
            action = a.action(action)
        return action


def _guess_algo(path: Path) -> str:
    import zipfile

    with zipfile.ZipFile(path) as zf:
        data = zf.read("data").decode()
    return "sac" if "SACPolicy" in data else "ppo"


def load_policy(spec: str | Path, deterministic: bool = True) -> SB3Policy:
    """Load a trained policy (see :func:`resolve_policy` for what ``spec`` may be)."""
    return SB3Policy(spec, deterministic=deterministic)


SHIPPED_FILES = ("config.yaml", "metrics.json", "learning_curve.png")


def export_policy(run_dir: str | Path, dest: str | Path, best: bool = False) -> Path:
    """Copy what acting needs (model, statistics, config, metrics, curve) out of a run directory.

    ``best=True`` ships ``best_model.zip`` with the statistics saved alongside it. The model
    keeps its optimizer state, so it can be trained further.
    """
    import shutil

    run_dir, dest = Path(run_dir), Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    model = "best_model.zip" if best else "model.zip"
    shutil.copyfile(run_dir / model, dest / "model.zip")
    stats = run_dir / STATS_NAMES[model]
    if stats.is_file():
        shutil.copyfile(stats, dest / "vecnormalize.pkl")
    for name in SHIPPED_FILES:
        if (run_dir / name).is_file():
            shutil.copyfile(run_dir / name, dest / name)
    return dest


def check_observation_shape(policy: Any, env: Any) -> None:
    """Raise a ValueError naming both shapes if ``policy`` (an :class:`SB3Policy`) acts on
    observations of another shape than ``env``'s (e.g. a policy trained on another robot)."""
    want = tuple(getattr(policy, "obs_shape", ()) or ())
    have = tuple(env.observation_space.shape)
    if want and want != have:
        trained = getattr(policy, "env_id", None) or "another env"
        kwargs = getattr(policy, "env_kwargs", None)
        if kwargs:
            trained += " (" + ", ".join(f"{k}={v}" for k, v in kwargs.items()) + ")"
        spec = getattr(env, "spec", None)
        raise ValueError(f"policy {getattr(policy, 'name', policy)!r} was trained on {trained} "
                         f"with observations of shape {want}; {spec.id if spec else 'this env'} "
                         f"gives {have}")
