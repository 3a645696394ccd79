"""Estimates of the disturbance torque τ_d, and a joint-torque sensor model on top.

``MomentumObserver`` is the generalized-momentum observer (De Luca; Haddadin et al., T-RO
2017): with ``p = M(q) q̇`` and ``ṗ = τ_cmd + τ_ext + C(q, q̇)ᵀ q̇ − g(q)``, the residual

    r = K_O ( p − p₀ − ∫ (τ_cmd + Cᵀq̇ − g + r) dt )

obeys ``ṙ = K_O (τ_ext − r)``: a first-order filter of the true external torque, with no
acceleration measurement. The Coriolis term needs care: ``Cᵀq̇`` is not the ``C q̇`` inside
``h = C q̇ + g`` that inverse dynamics returns; with ``Ṁ = C + Cᵀ`` the integrand is
``τ_cmd − h + Ṁ q̇ + r``, and ``∫ Ṁ q̇ dt`` over one step is taken as ``(M⁺ − M) q̇⁺``. That is
exact for PyBullet's semi-implicit Euler (``M (q̇⁺ − q̇) = dt (τ − h)``), so the discrete
residual is exactly ``r⁺ = r + K_O dt (τ_ext − r)``; the model terms are PyBullet's own mass
matrix and inverse dynamics (two calls per step).

``ExactEstimator`` returns ``Σ Jᵀ f`` from the simulator's contacts, for oracle experiments.
``TorqueSensor`` adds white noise, a per-episode bias (tared at episode start), first-order
lag and quantization; ``PRESETS`` holds the presets of ``touchloc/meshes/sensors.yaml``
(``ideal``, ``v0``, ``panda``, ``harsh``), each with the ``noise_std`` of its sensor alone
(``SensorSpec.noise_std``) and its model error (``SensorSpec.model``; the detector's noise
model under model error is :class:`touchloc.envs.sensing.Sensing`'s ``noise_std``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numba import njit

from touchloc.envs.arm import Arm
from touchloc.envs.contacts import contact_torque, contacts
from touchloc.envs.model_error import ModelErrorSpec
from touchloc.meshes import mesh_root, sensor_presets

DEFAULT_GAIN = 100.0  # 1/s: 10 ms time constant, settles (e^-5) in 50 ms
_NOISE_BLOCK = 256  # sensor readings whose white noise is drawn at once


class MomentumObserver:
    """Discrete generalized-momentum observer of τ_ext (n,) N·m, gain ``gain`` = K_O in 1/s.

    Call ``reset()`` whenever the arm was teleported, then ``update()`` after every physics
    step; each update returns the current estimate.
    """

    def __init__(self, arm: Arm, gain: float = DEFAULT_GAIN) -> None:
        dt = arm.sim.timestep
        if not (np.isfinite(gain) and 0.0 < gain * dt < 1.0):
            raise ValueError(f"gain K_O must satisfy 0 < K_O·dt < 1, got K_O={gain}, dt={dt}")
        self.arm = arm
        self.gain = float(gain)
        self.reset()

    def reset(self) -> None:
        """Start over from the arm's current state with a zero estimate."""
        _, qd, M, h = self.arm.dynamics()
        self._M, self._h = M, h
        self._p0 = self._M @ qd
        self._integral = np.zeros(self.arm.dof)
        self.estimate = np.zeros(self.arm.dof)
        self._step = self.arm.sim.n_steps

    def update(self) -> np.ndarray:
        """Advance over the physics step just taken; returns the estimate (n,) N·m."""
        arm = self.arm
        if arm.sim.n_steps != self._step + 1:
            raise RuntimeError(
                f"observer must be updated after every single step (last update at step "
                f"{self._step}, simulator at {arm.sim.n_steps}); call reset() after jumps"
            )
        self._step = arm.sim.n_steps
        _, qd, M, h = arm.dynamics()  # shared with the controller's next substep
        self.estimate = _observer_step(self._integral, self.estimate, arm.tau_cmd, M, self._M,
                                       self._h, qd, self._p0, arm.sim.timestep, self.gain)
        self._M = M
        self._h = h
        return self.estimate


@njit(cache=True)
def _observer_step(integral, estimate, tau_cmd, M, M_prev, h_prev, qd, p0, dt, gain):
    """One observer step: ``integral`` (n,) += dt (τ_cmd − h⁻ + r) + (M − M⁻) q̇ in place;
    returns the new estimate ``r = K_O (M q̇ − p₀ − integral)`` (n,)."""
    n = qd.shape[0]
    out = np.empty(n)
    for i in range(n):
        dm = 0.0
        p = 0.0
        for j in range(n):
            dm += (M[i, j] - M_prev[i, j]) * qd[j]
            p += M[i, j] * qd[j]
        integral[i] += dt * (tau_cmd[i] - h_prev[i] + estimate[i]) + dm
        out[i] = gain * (p - p0[i] - integral[i])
    return out


class ExactEstimator:
    """Oracle: the exact ``Σ Jᵀ f`` (n,) N·m of the last step's contacts."""

    def __init__(self, arm: Arm) -> None:
        self.arm = arm
        self.estimate = np.zeros(arm.dof)

    def reset(self) -> None:
        self.estimate = np.zeros(self.arm.dof)

    def update(self) -> np.ndarray:
        self.estimate = contact_torque(self.arm, contacts(self.arm))
        return self.estimate


@dataclass(frozen=True)
class SensorSpec:
    """Joint-torque sensing errors, per joint, all in N·m (``lag`` in s).

    ``noise_rms``: white noise; ``bias_std``: std of a constant bias drawn per episode;
    ``lag``: first-order time constant (0: none); ``quantum``: resolution (0: none);
    ``tare_steps``: steps averaged at episode start and subtracted (0: no taring).
    ``model``: the robot's model error (a ``ModelErrorSpec`` or its keywords; default none).
    """

    noise_rms: float = 0.0
    bias_std: float = 0.0
    lag: float = 0.0
    quantum: float = 0.0
    tare_steps: int = 0
    noise_floor: float = 1e-3  # N·m, smallest noise_std ever assumed (numerical slack)
    margin: float = 2.0  # noise_std = margin × the RMS error of a reading
    model: ModelErrorSpec = ModelErrorSpec()

    def __post_init__(self) -> None:
        if isinstance(self.model, Mapping):
            object.__setattr__(self, "model", ModelErrorSpec(**self.model))

    @property
    def reading_rms(self) -> float:
        """RMS error (N·m) of one reading at rest without contact.

        White noise, plus the quantization's uniform error (Δ²/12); plus, without taring, the
        bias; with taring, the tare's own error (noise averaged over ``tare_steps``).
        """
        var = self.noise_rms**2 + self.quantum**2 / 12.0
        if self.tare_steps > 0:
            var += self.noise_rms**2 / self.tare_steps
        else:
            var += self.bias_std**2
        return float(np.sqrt(var))

    @property
    def noise_std(self) -> float:
        """Per-joint std (N·m) that detection and localization should assume: ``margin`` times
        ``reading_rms`` (never below ``noise_floor``). With margin 2 the chi-square statistic
        of pure sensor noise is a quarter of its nominal value, so false alarms at the default
        rate are practically impossible, while leaving room for errors the sensor model does
        not have (model error of a real robot, slow drift after the tare)."""
        return max(self.noise_floor, self.margin * self.reading_rms)


def _presets() -> dict[str, SensorSpec]:
    out = {}
    for name, kw in sensor_presets().items():
        try:
            out[name] = SensorSpec(**kw)
        except TypeError as e:
            raise ValueError(f"{mesh_root() / 'sensors.yaml'}: preset {name!r}: {e}") from None
    return out


#: the presets of ``touchloc/meshes/sensors.yaml`` (where each value comes from is noted there)
PRESETS: dict[str, SensorSpec] = _presets()


def sensor_spec(preset: str | SensorSpec) -> SensorSpec:
    """A ``SensorSpec`` from a preset name ('ideal', 'v0', 'panda', 'harsh') or a spec."""
    if isinstance(preset, SensorSpec):
        return preset
    try:
        return PRESETS[preset]
    except KeyError:
        raise ValueError(
            f"unknown sensor preset {preset!r}; presets are {sorted(PRESETS)}"
        ) from None


class TorqueSensor:
    """Turns a τ_d estimate into what a joint-torque sensor stack would report.

    ``reading = Q(lag(τ + b) + w) − offset``: bias b drawn per episode, first-order lag,
    white noise w, quantization Q, and the tare ``offset`` (mean of the first ``tare_steps``
    raw readings after ``reset``; 0 until then — check ``ready``). Seeded by ``rng``.
    """

    def __init__(
        self,
        dof: int,
        preset: str | SensorSpec = "ideal",
        rng: np.random.Generator | int | None = None,
        dt: float = 1e-3,
    ) -> None:
        self.spec = sensor_spec(preset)
        self.dof = int(dof)
        self.dt = float(dt)
        # the lag's per-step gain, once: read() runs every physics step
        self._lag_gain = 1.0 - np.exp(-self.dt / self.spec.lag) if self.spec.lag > 0.0 else 0.0
        self.rng = np.random.default_rng(rng)
        self.reset()

    @property
    def noise_std(self) -> float:
        """N·m per joint to pass to ``detect``/``Localizer`` (see ``SensorSpec.noise_std``)."""
        return self.spec.noise_std

    @property
    def ready(self) -> bool:
        """True once the tare is done (always, without taring)."""
        return self._tare_left == 0

    def reset(self, rng: np.random.Generator | int | None = None) -> None:
        """New episode: draw a new bias, clear the lag, start taring."""
        if rng is not None:
            self.rng = np.random.default_rng(rng)
        self.bias = self.rng.normal(0.0, self.spec.bias_std, self.dof)
        self._lagged: np.ndarray | None = None
        self.offset = np.zeros(self.dof)
        self._tare_left = self.spec.tare_steps
        self._tare_sum = np.zeros(self.dof)
        self._noise = np.zeros((0, self.dof))  # white noise drawn ahead, a row per reading
        self._next = 0

    def read(self, tau: np.ndarray) -> np.ndarray:
        """One reading (n,) N·m of the true/estimated torque ``tau`` (n,) N·m."""
        s = self.spec
        if self._next == self._noise.shape[0]:
            # the same values, in the same order, as one draw per reading
            self._noise = self.rng.normal(0.0, s.noise_rms, (_NOISE_BLOCK, self.dof))
            self._next = 0
        first = self._lagged is None
        if first:
            self._lagged = np.empty(self.dof)
        raw = _sensor_step(np.asarray(tau, float), self.bias, self._lagged,
                           self._lag_gain if s.lag > 0.0 and not first else 1.0,
                           self._noise[self._next], s.quantum)
        self._next += 1
        if self._tare_left > 0:
            self._tare_sum += raw
            self._tare_left -= 1
            if self._tare_left == 0:
                self.offset = self._tare_sum / s.tare_steps
        return raw - self.offset


@njit(cache=True)
def _sensor_step(tau, bias, lagged, lag_gain, noise, quantum):
    """The raw reading (n,): ``lagged`` (n,) += lag_gain (τ + b − lagged) in place (gain 1:
    no lag, or the first reading), plus ``noise``, quantized to ``quantum`` (0: not)."""
    n = tau.shape[0]
    raw = np.empty(n)
    for i in range(n):
        x = tau[i] + bias[i]
        if lag_gain == 1.0:
            lagged[i] = x
        else:
            lagged[i] += lag_gain * (x - lagged[i])
        r = lagged[i] + noise[i]
        if quantum > 0.0:
            r = np.round(r / quantum) * quantum
        raw[i] = r
    return raw
