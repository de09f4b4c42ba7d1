"""The simulator jitted under JAX: the same pure functions as the numpy path, compiled.

:func:`ais_follow.sim.simulator.reset_batch` and :func:`~ais_follow.sim.simulator.step_batch`
compute in the namespace of their inputs, so given JAX arrays they trace into XLA programs.
This module compiles them (the environment config is a static argument: one program per
config and batch size) and provides

- :class:`JaxFollowingSimulator`, a drop-in for :class:`~ais_follow.sim.simulator.
  FollowingSimulator` that takes its random numbers from the same numpy ``Generator`` (so its
  trajectories equal the numpy path's to rounding) and runs the step compiled;
- :func:`draw_reset` and :func:`draw_step`, the random numbers from JAX keys;
- :func:`rollout_summary`, the evaluation rollout of :mod:`ais_follow.sim.rollout` as one
  ``lax.scan``.

Importing this module turns on JAX's float64 (``jax_enable_x64``): the physics is float64,
as on the numpy path. JAX is an optional dependency (the ``jax`` extra).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from ais_follow.errors import AisFollowError

try:
    import jax
    import jax.numpy as jnp
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise AisFollowError(
        "the JAX backend needs JAX: pip install 'aisfollow[jax]' (CPU jaxlib, optax)"
    ) from exc

from ais_follow.sim.observation import FollowerState, ObservationSpec
from ais_follow.sim.processes import ADVANCE_DRAWS
from ais_follow.sim.rollout import EpisodeSummary, accumulate, start_summary
from ais_follow.sim.simulator import (
    STEP_INFO,
    BatchState,
    EnvConfig,
    FollowingSimulator,
    ResetDraws,
    follower_state,
    reset_batch,
    step_batch,
)
from ais_follow.sim.simulator import draw_reset as numpy_draw_reset
from ais_follow.sim.simulator import draw_step as numpy_draw_step

jax.config.update("jax_enable_x64", True)

JaxAct = Callable[[FollowerState], Any]
"""A traceable batch controller: follower states (JAX arrays) to power shares in [0, 1]."""


def draw_reset(key: jax.Array, n: int) -> ResetDraws:
    """The random numbers of a reset from a JAX key."""
    leader, river, follower = jax.random.split(key, 3)
    return ResetDraws(
        jax.random.uniform(leader, (n,), dtype=jnp.float64),
        jax.random.normal(river, (3, n), dtype=jnp.float64),
        jax.random.uniform(follower, (n,), dtype=jnp.float64),
    )


def draw_step(key: jax.Array, n: int) -> jax.Array:
    """The random numbers of a step from a JAX key: ``(ADVANCE_DRAWS, n)`` standard normal."""
    return jax.random.normal(key, (ADVANCE_DRAWS, n), dtype=jnp.float64)


@functools.partial(jax.jit, static_argnums=0)
def reset(config: EnvConfig, draws: ResetDraws) -> BatchState:
    """:func:`~ais_follow.sim.simulator.reset_batch`, compiled."""
    return reset_batch(config, draws)


@functools.partial(jax.jit, static_argnums=0)
def step(
    config: EnvConfig, state: BatchState, action: jax.Array, normals: jax.Array
) -> tuple[BatchState, dict[str, jax.Array]]:
    """:func:`~ais_follow.sim.simulator.step_batch`, compiled."""
    return step_batch(config, state, action, normals)


@functools.partial(jax.jit, static_argnums=0)
def _observe(spec: ObservationSpec, state: BatchState) -> jax.Array:
    return spec.build(follower_state(state))


@functools.partial(jax.jit, static_argnums=(0, 1))
def _step_observe(
    config: EnvConfig,
    spec: ObservationSpec,
    state: BatchState,
    action: jax.Array,
    normals: jax.Array,
) -> tuple[BatchState, jax.Array, jax.Array]:
    new_state, info = step_batch(config, state, action, normals)
    stacked = jnp.stack([jnp.asarray(info[k], jnp.float64) for k in STEP_INFO])
    return new_state, spec.build(follower_state(new_state)), stacked


_BOOLEAN_INFO = frozenset({"collision", "grounding", "terminated", "truncated"})


class JaxFollowingSimulator(FollowingSimulator):
    """The batched simulator with a compiled step: a ``FollowingSimulator`` on JAX arrays.

    Random numbers come from the numpy ``Generator`` passed to :meth:`reset` and
    :meth:`step`, drawn exactly as the numpy simulator draws them, so both give the same
    episodes (to float64 rounding). The batch stays in JAX arrays between steps; outputs,
    :attr:`state` and :meth:`follower_state` are numpy.

    Parameters
    ----------
    config
        Environment settings.
    n
        Batch size.
    """

    @property
    def state(self) -> BatchState | None:
        """The batch now, as numpy arrays (``None`` before :meth:`reset`)."""
        if self._state is None:
            return None
        return jax.tree_util.tree_map(np.asarray, self._state)

    @state.setter
    def state(self, value: BatchState | None) -> None:
        self._state = value

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """Start every episode; return the observations ``(n, spec.size)``."""
        draws = ResetDraws(*(jnp.asarray(d) for d in numpy_draw_reset(rng, self.n)))
        self._state = reset(self.config, draws)
        return self.observe()

    def observe(self) -> np.ndarray:
        """The normalised observations, float32 ``(n, spec.size)``."""
        assert self._state is not None, "call reset() first"
        return np.asarray(_observe(self.spec, self._state))

    def step(
        self, action: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Advance every episode one step; as :meth:`FollowingSimulator.step`."""
        assert self._state is not None, "call reset() first"
        normals = numpy_draw_step(rng, self.n)
        action = np.asarray(action, float).reshape(self.n)
        self._state, obs, stacked = _step_observe(
            self.config, self.spec, self._state, action, normals
        )
        values = np.asarray(stacked)
        info = {
            key: (values[i] != 0) if key in _BOOLEAN_INFO else values[i]
            for i, key in enumerate(STEP_INFO)
        }
        return np.asarray(obs), info


def rollout_scan(
    config: EnvConfig, act: JaxAct, draws: ResetDraws, step_normals: jax.Array
) -> EpisodeSummary:
    """The evaluation rollout as a traceable ``lax.scan`` (call it inside ``jit``/``vmap``).

    Parameters
    ----------
    config
        The environment.
    act
        Traceable controller.
    draws
        Reset draws of the batch.
    step_normals
        ``(steps, ADVANCE_DRAWS, episodes)`` innovations.
    """
    state = reset_batch(config, draws)
    n = state.speed_ms.shape[0]

    def one_step(
        carry: tuple[BatchState, EpisodeSummary], xs: tuple[jax.Array, jax.Array]
    ) -> tuple[tuple[BatchState, EpisodeSummary], None]:
        state, summary = carry
        index, normals = xs
        state, info = step_batch(config, state, act(follower_state(state)), normals)
        return (state, accumulate(summary, index, info, config.dt_s)), None

    steps = jnp.arange(step_normals.shape[0])
    (_, summary), _ = jax.lax.scan(one_step, (state, start_summary(n, jnp)), (steps, step_normals))
    return summary


_rollout = jax.jit(rollout_scan, static_argnums=(0, 1))


def rollout_summary(
    config: EnvConfig,
    act: JaxAct,
    episodes: int,
    key: jax.Array | None = None,
    draws: tuple[ResetDraws, Any] | None = None,
) -> EpisodeSummary:
    """Run ``episodes`` AR(1) episodes in one compiled ``lax.scan`` and summarise them.

    The step and the per-episode bookkeeping are those of the numpy rollout
    (:func:`ais_follow.sim.rollout.rollout` with :func:`~ais_follow.sim.rollout.accumulate`).

    Parameters
    ----------
    config
        The environment.
    act
        Traceable controller (its identity is part of the compiled program's cache key: pass
        the same function object to reuse the compilation).
    episodes
        Batch size.
    key
        JAX key of the random numbers (or ``draws``).
    draws
        The reset draws and the step normals ``(episode_steps, ADVANCE_DRAWS, episodes)``,
        for example from a numpy ``Generator`` to reproduce a numpy rollout.
    """
    if draws is None:
        if key is None:
            raise ValueError("give a key or the draws")
        reset_key, steps_key = jax.random.split(key)
        reset_draws = draw_reset(reset_key, episodes)
        keys = jax.random.split(steps_key, config.episode_steps)
        step_normals = jax.vmap(lambda k: draw_step(k, episodes))(keys)
    else:
        reset_draws = ResetDraws(*(jnp.asarray(d) for d in draws[0]))
        step_normals = jnp.asarray(draws[1])
    summary = _rollout(config, act, reset_draws, step_normals)
    return jax.tree_util.tree_map(np.asarray, summary)
