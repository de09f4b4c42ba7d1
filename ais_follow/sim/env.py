"""The gymnasium vessel-following environment, ``aisfollow/VesselFollowing-v0``.

Importing the package registers it (``ais_follow.register_envs``): ``import ais_follow``
then ``gymnasium.make("aisfollow/VesselFollowing-v0")``, or in one step
``gymnasium.make("ais_follow:aisfollow/VesselFollowing-v0")``.

A single-episode view of :class:`ais_follow.sim.simulator.FollowingSimulator` (the same physics
and bookkeeping as the batched runs; not a second implementation).

## Description
A follower vessel (the study's 110 m, 3174 t, 1 MW inland cargo vessel, longitudinal dynamics
of :mod:`ais_follow.sim.dynamics`) controls its engine power behind a leader whose speed, and the
river's depth below keel, cross-section and stream, follow independent AR(1) processes.

## Action space
``Box(0, 1, (1,), float32)``: the engine power as a share of ``P_max`` (``P = a P_max``; no
negative power).

## Observation space
``Box(-inf, inf, (k,), float32)``: the study's normalised state (``k = 7``), plus the time
gap over ``t_scale_s`` with ``time_gap_observation`` and the coast gap over ``g_scale`` with
``coast_gap_observation`` (:class:`ais_follow.sim.observation.ObservationSpec`):

===  =============================  =========================
 #   observation                    scale
===  =============================  =========================
 0   speed over ground / v_scale    v_scale = 6 m/s
 1   engine power / P_max           P_max = 1 MW
 2   bow-to-stern gap / g_scale     g_scale = 800 m
 3   (speed - leader speed) / v     v_scale
 4   depth below keel / h_scale     h_scale = 3 m
 5   cross-section / A_scale        A_scale = 1500 m^2
 6   stream / v_scale               v_scale (negative: against)
===  =============================  =========================

## Reward
``r = f_T(T | mu, sigma) - beta * (dt / P_max * dP/dt)^2`` with ``T = gap / speed through
the water`` (lognormal density; 0 where that speed is not positive). ``info`` carries the
terms (``safety``, ``comfort``, ``reward``), the gap, time gap, speeds and the river state.

## Starting state
``P_0 = 0``; follower and leader speeds uniform in [2, 6] m/s (the follower's capped at 0.9 of
its limit speed through the water); river values from the stationary distributions of their
processes; gap 600 m.

## Episode end
Terminated on collision (gap <= 0) or grounding (depth below keel minus squat below 0);
truncated after 500 steps of 1 s.

## Backends
``backend="auto"`` (default) steps the episode with the compiled JAX step
(:class:`ais_follow.sim.jax_backend.JaxFollowingSimulator`) where JAX is installed, else with
numpy; ``"numpy"`` or ``"jax"`` choose. Both draw their random numbers from the env's
``np_random`` in the same order and give the same episodes to float64 rounding (tested to
1e-9). The JAX step is the faster by measurement (``benchmarks/env.py``); its first step in a
process compiles it (about a second per environment config).

## Version history
- v0: first version, the study's environment.
"""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ais_follow.configs import from_dict, read_toml
from ais_follow.errors import ConfigError
from ais_follow.reward.config import load_time_gap_law
from ais_follow.reward.function import RewardConfig
from ais_follow.sim.simulator import EnvConfig, FollowingSimulator, observation_size

BACKENDS = ("auto", "numpy", "jax")
"""Simulator backends of the environment."""


def resolve_backend(backend: str) -> str:
    """``"numpy"`` or ``"jax"`` for a requested backend (``"auto"``: JAX where installed)."""
    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if backend == "auto":
        return "jax" if importlib.util.find_spec("jax") is not None else "numpy"
    return backend


def make_simulator(config: EnvConfig, n: int, backend: str = "auto") -> Any:
    """A batched simulator of ``n`` episodes on ``backend`` (see :func:`resolve_backend`)."""
    if resolve_backend(backend) == "jax":
        from ais_follow.sim.jax_backend import JaxFollowingSimulator

        return JaxFollowingSimulator(config, n=n)
    return FollowingSimulator(config, n=n)


class VesselFollowingEnv(gym.Env):
    """Vessel following with realistic longitudinal dynamics under AR(1) disturbances.

    Parameters
    ----------
    config
        Environment settings; default the study's.
    reward
        Reward parameters (replacing ``config.reward``), or a path to a ``reward.toml`` from
        ``aisfollow fit-reward`` (replacing only its time-gap law; ``beta`` stays).
    backend
        ``"auto"`` (JAX where installed), ``"numpy"`` or ``"jax"``: which simulator steps the
        episode (the same episodes either way).
    """

    metadata = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(
        self,
        config: EnvConfig | None = None,
        reward: RewardConfig | str | Path | None = None,
        backend: str = "auto",
    ) -> None:
        config = config or EnvConfig()
        if isinstance(reward, str | Path):
            reward = load_time_gap_law(reward).apply(config.reward)
        if reward is not None:
            config = replace(config, reward=reward)
        self.config = config
        self.backend = resolve_backend(backend)
        self.simulator = make_simulator(config, 1, self.backend)
        self.action_space = gym.spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(observation_size(self.config),), dtype=np.float32
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode (seeded through gymnasium's ``np_random``)."""
        super().reset(seed=seed)
        obs = self.simulator.reset(self.np_random)
        self._done = False
        return obs[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply the engine power share ``action`` for one step.

        Raises
        ------
        ValueError
            For an action that is not one finite number.
        RuntimeError
            When called before :meth:`reset` or after the episode ended (terminated or
            truncated), until :meth:`reset`.
        """
        values = np.asarray(action, dtype=float)
        if values.size != 1 or not np.isfinite(values).all():
            raise ValueError(
                f"action must be one finite engine power share in [0, 1], got {action!r}"
            )
        if getattr(self, "_done", True):
            raise RuntimeError("step() called before reset() or after the episode ended")
        obs, info = self.simulator.step(values.reshape(1), self.np_random)
        scalar = {k: (v[0].item() if isinstance(v, np.ndarray) else v) for k, v in info.items()}
        self._done = bool(scalar["terminated"]) or bool(scalar["truncated"])
        return (
            obs[0],
            float(scalar["reward"]),
            bool(scalar["terminated"]),
            bool(scalar["truncated"]),
            scalar,
        )


def load_env_config(path: str | Path) -> EnvConfig:
    """Read an environment config from TOML (tables ``[env]``, ``[env.vessel]``, ...).

    Every key is checked against :class:`ais_follow.sim.simulator.EnvConfig` and its nested
    dataclasses; unknown keys and wrong types are errors naming the file and the key.
    """
    data = read_toml(path)
    return from_dict(EnvConfig, data.get("env", {}), f"{path} [env]")
