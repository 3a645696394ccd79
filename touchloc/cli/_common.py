"""What every command shares: the parser class, the misuse error, argument types and checks."""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn

# The ids and baseline names shown in help texts. Importing touchloc.envs (PyBullet, numba) to
# list them would cost seconds and print PyBullet's banner on every --help;
# tests/test_cli.py checks these against touchloc.envs' ENV_IDS and RETREAT_IDS and training's
# BASELINES.
ENV_IDS = ("touchloc/CurvedArmRecovery-v1", "touchloc/PandaRecovery-v1",
           "touchloc/PlanarArmRecovery-v1", "touchloc/CurvedArmRecovery-v0",
           "touchloc/PandaRecovery-v0", "touchloc/PlanarArmRecovery-v0")
RETREAT_IDS = ("touchloc/CurvedArmRetreat-v1", "touchloc/PandaRetreat-v1",
               "touchloc/PlanarArmRetreat-v1")
BASELINES = ("blind_detour", "reflex", "reflex_retreat", "retreat_localized", "retreat_oracle",
             "reverse", "safe_position", "stop")
LOCALIZATIONS = ("estimate", "oracle", "none")


class UsageError(Exception):
    """A command was given input it cannot use; the message names the problem (exit 2)."""


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows defaults, except where there is none to show (None, a store_true flag)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default is None or action.default is False or not action.help:
            return action.help or ""
        return super()._get_help_string(action)


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (``prog: error: ...``) and exit 2."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


def _int_at_least(minimum: int, text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _int_at_least(1, text)


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _int_at_least(0, text)


def value(text: str) -> object:
    """A command-line value read as YAML, except that a number YAML 1.1 reads as a string
    (``1e-4``: no dot) is the number."""
    import yaml

    parsed = yaml.safe_load(text)
    if isinstance(parsed, str):
        try:
            return float(parsed)
        except ValueError:
            pass
    return parsed


def override(text: str) -> tuple[str, object]:
    """argparse type: ``KEY=VALUE`` -> (key, :func:`value` of VALUE)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.strip(), value(raw)


def config_choice(text: str | None) -> str | bool | None:
    """A ``--config`` value as the training functions take it: not given, the shipped config
    for the env and algo (``True``); ``none`` (any case), SB3's defaults (``None``); else the
    path."""
    if text is None:
        return True
    return None if text.lower() == "none" else text


def env_help(what: str = "env id") -> str:
    return f"{what}: " + ", ".join(ENV_IDS + RETREAT_IDS)


def check_env_id(env_id: str) -> str:
    """``env_id`` if it is a registered touchloc id (registers them); else a UsageError that
    lists the ids."""
    import gymnasium as gym

    import touchloc.envs

    known = touchloc.envs.ENV_IDS + touchloc.envs.RETREAT_IDS
    if env_id not in known and env_id not in gym.registry:
        raise UsageError(f"unknown env id {env_id!r}; ids are " + ", ".join(known))
    return env_id


def write_text(path, text: str) -> None:
    """Write ``text`` to ``path``, making its directory."""
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
