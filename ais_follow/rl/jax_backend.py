"""DDPG, TD3 and SAC compiled in JAX: many seeds in one program, the simulator inside it.

The algorithms are stable-baselines3's (the reference implementation of the study's DDPG),
step for step:

- actor ``obs -> hidden (ReLU) -> 1 (tanh)``, critics ``[obs, action] -> hidden (ReLU) -> 1``,
  weights ``(out, in)`` initialised as torch's ``nn.Linear`` (uniform in
  ``+-1/sqrt(fan_in)``); Adam (``eps = 1e-8``) on actor and critics;
- actions in the actor's [-1, 1] scale: uniform random before ``learning_starts``, the
  actor's after; Ornstein-Uhlenbeck noise added in that scale every step, then clipped; the
  noise restarts at every episode end; the environment gets ``low + (a + 1) / 2 (high - low)``;
- replay of ``(obs, next_obs, action, reward, terminated, ended)``: a time-out (truncation)
  is not terminal, the terminal observation is the next observation; with ``n_steps`` > 1
  the target sums the rewards up to the episode's end or the newest row, as
  stable-baselines3's ``NStepReplayBuffer`` (:func:`gather_n_step`);
- updates after each ``train_freq`` steps once ``timesteps > learning_starts``,
  ``gradient_steps`` of them: critic first (target ``r + gamma^m (1 - terminated) min_k
  Q'_k(s', clip(mu'(s') + clip(N(0, s^2), -c, c), -1, 1))``, the sum of the critics' mean
  squared errors), then, every ``policy_delay`` updates, the actor (``-mean Q_1(s, mu(s))``
  with the updated critic) and the Polyak targets (``tau``). DDPG is TD3 with one critic,
  ``policy_delay`` 1 and no target noise, as in stable-baselines3.
- SAC (:func:`sac_update`, stable-baselines3's ``SAC.train``): the actor's last layer has two
  outputs, the mean and the log standard deviation (clipped to [-20, 2]) of a Gaussian
  squashed by a tanh; it explores by sampling that Gaussian (no Ornstein-Uhlenbeck noise).
  Each update first steps the entropy coefficient (where learned), then the twin critics
  (target ``r + gamma^m (1 - terminated) (min_k Q'_k(s', a') - alpha log pi(a'|s'))``,
  ``a'`` sampled, half the sum of the mean squared errors), then the actor (``mean(alpha
  log pi(a|s) - min_k Q_k(s, a))``), then the critics' Polyak targets; there is no actor
  target. The policy kept (evaluation, ``policy.json``) is ``tanh`` of the mean.

One training step of one seed is a pure function of its :class:`SeedState` (networks,
optimisers, replay buffer, environment, noise, key), and ``lax.scan`` runs ``eval_every``
steps of it per call. Every seed runs the same single-seed program and its numbers come only
from its own key, so its run does not depend on which seeds are trained beside it.
Evaluation is the shared compiled rollout
(:func:`ais_follow.sim.jax_backend.rollout_scan`) on the numpy rollout's held-back episodes
(:func:`ais_follow.sim.rollout.numpy_draws`), with the actor in float64 as
:class:`~ais_follow.rl.policy.NumpyActor` runs it. Networks train in float32 (as torch's);
the simulator is float64.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ais_follow.errors import AisFollowError, ConfigError, named_config_errors

try:
    import jax
    import jax.numpy as jnp
    import optax
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise AisFollowError(
        "the JAX training backend needs JAX and optax: pip install 'aisfollow[jax]'"
    ) from exc

from ais_follow.rl.config import AlgorithmConfig, TrainConfig
from ais_follow.rl.policy import NumpyActor
from ais_follow.rl.shaping import shaped_reward
from ais_follow.sim import jax_backend as sim_jax  # turns on float64 for the simulator
from ais_follow.sim.observation import ObservationSpec
from ais_follow.sim.rollout import EpisodeSummary, numpy_draws, summarise
from ais_follow.sim.simulator import (
    BatchState,
    draw_reset,
    follower_state,
    reset_batch,
    step_batch,
)

ACTION_LOW = 0.0
"""Lower end of the environment's action (power share)."""
ACTION_HIGH = 1.0
"""Upper end of the environment's action (power share)."""

Layers = tuple[tuple[jax.Array, jax.Array], ...]
"""An MLP as ``((weight (out, in), bias (out,)), ...)``."""


class Networks(NamedTuple):
    """Actor, critics and their targets of one seed (SAC does not use ``actor_target``)."""

    actor: Layers
    critics: tuple[Layers, ...]
    actor_target: Layers
    critics_target: tuple[Layers, ...]


class Replay(NamedTuple):
    """A seed's replay buffer: one row per transition (one write, one gather per minibatch).

    Row ``t % buffer_size`` holds step ``t``: ``obs`` (k), ``next_obs`` (k), ``action``,
    ``reward``, ``terminated``, ``ended`` (terminated or truncated; float32;
    :func:`transition_row`, :func:`gather_n_step`).
    """

    rows: jax.Array


class EntropyState(NamedTuple):
    """SAC's entropy coefficient: ``log(alpha)`` ``(1,)`` and its Adam state."""

    log_coef: jax.Array
    opt: Any


class SeedState(NamedTuple):
    """Everything of one seed's run (a pytree); ``entropy`` only for SAC."""

    nets: Networks
    actor_opt: Any
    critic_opt: Any
    replay: Replay
    env: BatchState
    obs: jax.Array
    noise: jax.Array
    key: jax.Array
    timesteps: jax.Array
    n_updates: jax.Array
    entropy: EntropyState | None = None


LOG_STD_MIN = -20.0
"""Lowest log standard deviation of SAC's Gaussian (stable-baselines3's)."""
LOG_STD_MAX = 2.0
"""Highest log standard deviation of SAC's Gaussian (stable-baselines3's)."""
SQUASH_EPSILON = 1e-6
"""Added inside ``log(1 - tanh(u)^2)`` of the squashed log-density (stable-baselines3's)."""


def n_critics(algo: AlgorithmConfig) -> int:
    """Critics of the algorithm: 1 for DDPG, 2 for TD3 and SAC."""
    return 1 if algo.name == "ddpg" else 2


def actor_outputs(algo: AlgorithmConfig) -> int:
    """Outputs of the actor's last layer: the action, or SAC's mean and log std."""
    return 2 if algo.name == "sac" else 1


def algorithm_settings(algo: AlgorithmConfig) -> tuple[int, float, float]:
    """``policy_delay``, ``target_policy_noise``, ``target_noise_clip`` as SB3 uses them."""
    if algo.name == "td3":
        return algo.policy_delay, algo.target_policy_noise, algo.target_noise_clip
    return 1, 0.0, 0.0


def init_mlp(rng: np.random.Generator, sizes: Sequence[int]) -> Layers:
    """Torch ``nn.Linear`` initialisation: weights and biases uniform in ``+-1/sqrt(fan_in)``.

    Drawn in numpy (float32); see :func:`init_seed`.
    """
    layers = []
    for fan_in, fan_out in itertools.pairwise(sizes):
        bound = 1.0 / math.sqrt(fan_in)
        w = rng.uniform(-bound, bound, (fan_out, fan_in)).astype(np.float32)
        b = rng.uniform(-bound, bound, (fan_out,)).astype(np.float32)
        layers.append((w, b))
    return tuple(layers)


def mlp(layers: Layers, x: jax.Array, output: str) -> jax.Array:
    """ReLU hidden layers; ``output`` ``tanh`` or ``linear``."""
    h = x
    for k, (w, b) in enumerate(layers):
        h = h @ w.T.astype(h.dtype) + b.astype(h.dtype)
        if k < len(layers) - 1:
            h = jnp.maximum(h, 0.0)
    return jnp.tanh(h) if output == "tanh" else h


def actor_mean(actor: Layers, obs: jax.Array) -> jax.Array:
    """The actor's output before its tanh ``(batch, 1)``: the action's, or SAC's mean."""
    return mlp(actor, obs, "linear")[..., :1]


def deterministic_action(actor: Layers, obs: jax.Array) -> jax.Array:
    """The policy's action in [-1, 1] ``(batch, 1)``: ``tanh`` of :func:`actor_mean`."""
    return jnp.tanh(actor_mean(actor, obs))


def squashed_gaussian_sample(
    actor: Layers, obs: jax.Array, normal: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """SAC's action ``tanh(mean + std e)`` and its log-density, as stable-baselines3's.

    Parameters
    ----------
    actor
        SAC's actor (last layer: mean, log standard deviation).
    obs
        Observations ``(batch, k)``.
    normal
        Standard normal draws ``e`` ``(batch, 1)``.

    Returns
    -------
    action, log_prob, mean
        Actions in [-1, 1] ``(batch, 1)``, ``log pi(action | obs)`` ``(batch,)`` (nats) and
        the Gaussian's mean ``(batch, 1)`` (the kept policy's output before its tanh).
    """
    out = mlp(actor, obs, "linear")
    mean = out[..., :1]
    log_std = jnp.clip(out[..., 1:2], LOG_STD_MIN, LOG_STD_MAX)
    std = jnp.exp(log_std)
    gaussian = mean + std * normal.astype(mean.dtype)
    action = jnp.tanh(gaussian)
    gaussian_log_prob = (
        -((gaussian - mean) ** 2) / (2.0 * std**2) - log_std - math.log(math.sqrt(2.0 * math.pi))
    )
    log_prob = jnp.sum(gaussian_log_prob, axis=-1) - jnp.sum(
        jnp.log(1.0 - action**2 + SQUASH_EPSILON), axis=-1
    )
    return action, log_prob, mean


def critic_value(layers: Layers, obs: jax.Array, action: jax.Array) -> jax.Array:
    """``Q(obs, action)``, ``(batch,)``."""
    return mlp(layers, jnp.concatenate([obs, action], axis=-1), "linear")[..., 0]


def env_action(scaled: jax.Array) -> jax.Array:
    """The environment's power share of an action in [-1, 1] (SB3's ``unscale_action``)."""
    return ACTION_LOW + 0.5 * (scaled + 1.0) * (ACTION_HIGH - ACTION_LOW)


def optimiser(algo: AlgorithmConfig) -> optax.GradientTransformation:
    """Adam as torch's defaults (betas 0.9 / 0.999, eps 1e-8)."""
    return optax.adam(algo.learning_rate, b1=0.9, b2=0.999, eps=1e-8)


def init_seed(config: TrainConfig, seed: int) -> SeedState:
    """The start of one seed's run: networks, optimisers, empty replay, first episode.

    Built in numpy from ``numpy.random.default_rng(seed)`` (networks, then the first
    episode's reset draws) and moved to the device: nothing to compile, where a compiled
    JAX initialisation cost about 2.4 s per run (eager JAX, about 0.1 s per small operation).
    The training key is ``jax.random.PRNGKey(seed)``.
    """
    algo = config.algorithm
    spec = ObservationSpec.from_env(config.env)
    rng = np.random.default_rng(seed)
    actor = init_mlp(rng, (spec.size, *algo.hidden, actor_outputs(algo)))
    critics = tuple(init_mlp(rng, (spec.size + 1, *algo.hidden, 1)) for _ in range(n_critics(algo)))
    env = reset_batch(config.env, draw_reset(rng, 1))
    state = SeedState(
        nets=Networks(actor, critics, actor, critics),  # the targets start equal
        actor_opt=_adam_start(algo, actor),
        critic_opt=_adam_start(algo, critics),
        replay=Replay(rows=np.zeros((algo.buffer_size, 2 * spec.size + ROW_FLAGS), np.float32)),
        env=env,
        obs=spec.build(follower_state(env))[0],
        noise=np.zeros((1,), np.float64),
        key=np.asarray(jax.random.PRNGKey(seed)),
        timesteps=np.zeros((), np.int64),
        n_updates=np.zeros((), np.int64),
        entropy=initial_entropy(algo),
    )
    return jax.device_put(state)


def initial_entropy(algo: AlgorithmConfig) -> EntropyState | None:
    """SAC's entropy coefficient at the start (``None`` for DDPG and TD3)."""
    if algo.name != "sac":
        return None
    log_coef = np.log(np.full((1,), algo.entropy_coefficient, np.float32))
    return EntropyState(log_coef=log_coef, opt=_adam_start(algo, log_coef))


def _adam_start(algo: AlgorithmConfig, params: Any) -> Any:
    """Adam's state before its first step: all zeros (step count and both moments)."""
    shapes = jax.eval_shape(optimiser(algo).init, params)
    return jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), shapes)


class Batch(NamedTuple):
    """A minibatch of transitions.

    ``reward`` is the (n-step) discounted reward sum and ``discount`` the factor on the
    target's bootstrap, ``gamma^m`` for ``m`` rewards summed. ``successor_obs`` is the
    observation one step after ``obs`` (``next_obs`` is ``m`` steps after it; ``None``: the
    same), for the actor's temporal smoothness term.
    """

    obs: jax.Array
    next_obs: jax.Array
    action: jax.Array
    reward: jax.Array
    terminated: jax.Array
    discount: jax.Array
    successor_obs: jax.Array | None = None


def smoothness_penalty(
    algo: AlgorithmConfig,
    actor: Layers,
    obs: jax.Array,
    action: jax.Array,
    successor_obs: jax.Array,
    obs_noise: jax.Array | None,
) -> jax.Array:
    """The actor's action-smoothness terms (CAPS), in the critic's value units.

    ``temporal_smoothness * mean |pi(s) - pi(s')|^p + spatial_smoothness * mean |pi(s) -
    pi(s + smoothness_noise * e)|^p`` (``e``: ``obs_noise``) with actions in the actor's
    [-1, 1] scale and ``p`` the ``smoothness_exponent``
    (:class:`ais_follow.rl.config.AlgorithmConfig`); 0 where both weights are 0.

    Parameters
    ----------
    algo
        The weights and the perturbation's standard deviation.
    actor
        The actor's layers.
    obs, successor_obs
        Observations and the ones a step later ``(batch, k)``.
    action
        The actor's actions for ``obs`` ``(batch, 1)`` (computed once by the caller).
    obs_noise
        Standard normal draws ``(batch, k)``; needed where ``spatial_smoothness`` > 0.
    """
    penalty = jnp.zeros((), jnp.float32)
    if algo.temporal_smoothness == 0 and algo.spatial_smoothness == 0:
        return penalty
    p = algo.smoothness_exponent
    if algo.temporal_smoothness > 0:
        change = jnp.abs(action - deterministic_action(actor, successor_obs))
        penalty = penalty + algo.temporal_smoothness * jnp.mean(change**p)
    if algo.spatial_smoothness > 0:
        if obs_noise is None:
            raise ValueError("the spatial smoothness term needs obs_noise")
        nearby = obs + algo.smoothness_noise * obs_noise.astype(obs.dtype)
        change = jnp.abs(action - deterministic_action(actor, nearby))
        penalty = penalty + algo.spatial_smoothness * jnp.mean(change**p)
    return penalty


def preactivation_cost(algo: AlgorithmConfig, preactivation: jax.Array) -> jax.Array:
    """``preactivation_penalty * mean z^2``, ``z`` the actor's output before its tanh.

    A saturated tanh passes almost no gradient: an actor whose ``z`` has drifted to -10
    (zero power) or +150 no longer learns from the critic. The term keeps ``z`` where it
    does (:class:`ais_follow.rl.config.AlgorithmConfig`).

    Parameters
    ----------
    algo
        The weight.
    preactivation
        The actor's outputs before the tanh ``(batch, 1)``.
    """
    return algo.preactivation_penalty * jnp.mean(preactivation**2)


def actor_loss_terms(
    algo: AlgorithmConfig,
    actor: Layers,
    obs: jax.Array,
    preactivation: jax.Array,
    successor_obs: jax.Array,
    obs_noise: jax.Array | None,
) -> jax.Array:
    """:func:`smoothness_penalty` plus :func:`preactivation_cost` (0 where both are off).

    ``preactivation`` is the kept policy's output before its tanh for ``obs`` (SAC: the
    mean), computed once by the caller.
    """
    action = jnp.tanh(preactivation)
    terms = smoothness_penalty(algo, actor, obs, action, successor_obs, obs_noise)
    if algo.preactivation_penalty > 0:
        terms = terms + preactivation_cost(algo, preactivation)
    return terms


def _polyak(tau: float, target: Any, online: Any) -> Any:
    """``(1 - tau) target + tau online``, leaf by leaf."""
    return jax.tree_util.tree_map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


def update(
    algo: AlgorithmConfig,
    nets: Networks,
    actor_opt: Any,
    critic_opt: Any,
    n_updates: jax.Array,
    batch: Batch,
    target_noise: jax.Array,
    obs_noise: jax.Array | None = None,
) -> tuple[Networks, Any, Any, jax.Array]:
    """One gradient step as stable-baselines3's ``TD3.train`` (DDPG: one critic, no delay).

    The actor's loss adds :func:`smoothness_penalty` and :func:`preactivation_cost` where
    their weights are set (not in stable-baselines3).

    Parameters
    ----------
    algo
        Settings (gamma, tau, the TD3 settings).
    nets, actor_opt, critic_opt, n_updates
        Networks, Adam states and the update count before this step.
    batch
        Minibatch; actions in [-1, 1].
    target_noise
        Standard normal draws ``(batch, 1)`` for the target policy smoothing (unused by DDPG).
    obs_noise
        Standard normal draws ``(batch, k)`` for the actor's spatial smoothness term.
    """
    opt = optimiser(algo)
    delay, noise_std, noise_clip = algorithm_settings(algo)
    noise = jnp.clip(target_noise.astype(jnp.float32) * noise_std, -noise_clip, noise_clip)
    next_action = jnp.clip(mlp(nets.actor_target, batch.next_obs, "tanh") + noise, -1.0, 1.0)
    next_q = jnp.min(
        jnp.stack([critic_value(c, batch.next_obs, next_action) for c in nets.critics_target]),
        axis=0,
    )
    target = jax.lax.stop_gradient(
        batch.reward + (1.0 - batch.terminated) * batch.discount * next_q
    )

    def critic_loss(critics: tuple[Layers, ...]) -> jax.Array:
        return sum(
            jnp.mean((critic_value(c, batch.obs, batch.action) - target) ** 2) for c in critics
        )

    grads = jax.grad(critic_loss)(nets.critics)
    steps, critic_opt = opt.update(grads, critic_opt, nets.critics)
    critics = optax.apply_updates(nets.critics, steps)
    n_updates = n_updates + 1

    def actor_and_targets(_: None) -> tuple[Networks, Any]:
        successor = batch.next_obs if batch.successor_obs is None else batch.successor_obs

        def actor_loss(actor: Layers) -> jax.Array:
            preactivation = actor_mean(actor, batch.obs)  # one forward pass for all terms
            action = jnp.tanh(preactivation)
            value = jnp.mean(critic_value(critics[0], batch.obs, action))
            extra = actor_loss_terms(algo, actor, batch.obs, preactivation, successor, obs_noise)
            return -value + extra

        grads = jax.grad(actor_loss)(nets.actor)
        steps, new_opt = opt.update(grads, actor_opt, nets.actor)
        actor = optax.apply_updates(nets.actor, steps)

        return (
            Networks(
                actor,
                critics,
                _polyak(algo.tau, nets.actor_target, actor),
                _polyak(algo.tau, nets.critics_target, critics),
            ),
            new_opt,
        )

    def critic_only(_: None) -> tuple[Networks, Any]:
        return Networks(nets.actor, critics, nets.actor_target, nets.critics_target), actor_opt

    if delay == 1:
        nets, actor_opt = actor_and_targets(None)
    else:
        nets, actor_opt = jax.lax.cond(n_updates % delay == 0, actor_and_targets, critic_only, None)
    return nets, actor_opt, critic_opt, n_updates


def sac_update(
    algo: AlgorithmConfig,
    nets: Networks,
    actor_opt: Any,
    critic_opt: Any,
    entropy: EntropyState,
    n_updates: jax.Array,
    batch: Batch,
    normals: jax.Array,
    obs_noise: jax.Array | None = None,
) -> tuple[Networks, Any, Any, EntropyState, jax.Array]:
    """One gradient step as stable-baselines3's ``SAC.train`` (``target_update_interval`` 1).

    The actor's loss adds :func:`actor_loss_terms` where their weights are set (not in
    stable-baselines3), on the kept policy ``tanh(mean)``.

    Parameters
    ----------
    algo
        Settings (gamma, tau, the entropy coefficient's).
    nets, actor_opt, critic_opt, entropy, n_updates
        Networks, Adam states, entropy coefficient and the update count before this step.
    batch
        Minibatch; actions in [-1, 1].
    normals
        Standard normal draws ``(batch, 2)``: column 0 samples the actions for ``obs``
        (actor and coefficient), column 1 those for ``next_obs`` (the critics' target), in
        the order stable-baselines3 draws them.
    obs_noise
        Standard normal draws ``(batch, k)`` for the actor's spatial smoothness term.
    """
    opt = optimiser(algo)
    normals = normals.astype(jnp.float32)
    _, log_prob, _ = squashed_gaussian_sample(nets.actor, batch.obs, normals[:, :1])
    coef = jnp.exp(entropy.log_coef)  # the value before this step's change, as SB3's
    if algo.learn_entropy_coefficient:
        aim = jax.lax.stop_gradient(log_prob + algo.target_entropy)
        grad = jax.grad(lambda log_coef: -jnp.mean(log_coef * aim))(entropy.log_coef)
        steps, entropy_opt = opt.update(grad, entropy.opt, entropy.log_coef)
        entropy = EntropyState(optax.apply_updates(entropy.log_coef, steps), entropy_opt)
    else:
        coef = jnp.full((1,), algo.entropy_coefficient, jnp.float32)

    next_action, next_log_prob, _ = squashed_gaussian_sample(
        nets.actor, batch.next_obs, normals[:, 1:2]
    )
    next_q = jnp.min(
        jnp.stack([critic_value(c, batch.next_obs, next_action) for c in nets.critics_target]),
        axis=0,
    )
    target = jax.lax.stop_gradient(
        batch.reward
        + (1.0 - batch.terminated) * batch.discount * (next_q - coef[0] * next_log_prob)
    )

    def critic_loss(critics: tuple[Layers, ...]) -> jax.Array:
        return 0.5 * sum(
            jnp.mean((critic_value(c, batch.obs, batch.action) - target) ** 2) for c in critics
        )

    grads = jax.grad(critic_loss)(nets.critics)
    steps, critic_opt = opt.update(grads, critic_opt, nets.critics)
    critics = optax.apply_updates(nets.critics, steps)
    successor = batch.next_obs if batch.successor_obs is None else batch.successor_obs

    def actor_loss(actor: Layers) -> jax.Array:
        action, log_prob, mean = squashed_gaussian_sample(actor, batch.obs, normals[:, :1])
        value = jnp.min(jnp.stack([critic_value(c, batch.obs, action) for c in critics]), axis=0)
        extra = actor_loss_terms(algo, actor, batch.obs, mean, successor, obs_noise)
        return jnp.mean(coef[0] * log_prob - value) + extra

    grads = jax.grad(actor_loss)(nets.actor)
    steps, actor_opt = opt.update(grads, actor_opt, nets.actor)
    actor = optax.apply_updates(nets.actor, steps)
    nets = Networks(
        actor, critics, nets.actor_target, _polyak(algo.tau, nets.critics_target, critics)
    )
    return nets, actor_opt, critic_opt, entropy, n_updates + 1


ROW_FLAGS = 4
"""Replay columns after the two observations: action, reward, terminated, ended."""


def transition_row(
    obs: jax.Array,
    next_obs: jax.Array,
    action: jax.Array,
    reward: Any,
    terminated: Any,
    ended: Any,
) -> jax.Array:
    """One replay row (float32) of a transition; ``ended``: terminated or truncated."""
    return jnp.concatenate(
        [
            obs.astype(jnp.float32),
            next_obs.astype(jnp.float32),
            *(
                jnp.reshape(x, (1,)).astype(jnp.float32)
                for x in (action, reward, terminated, ended)
            ),
        ]
    )


def gather_n_step(
    rows: jax.Array, stored: jax.Array, index: jax.Array, n_steps: int, gamma: float
) -> Batch:
    """The minibatch of replay rows ``index`` with ``n_steps``-step returns.

    From each sampled row the rewards of up to ``n_steps`` consecutive rows are summed,
    discounted, up to and including the first that ended its episode or is the newest row
    (``stored - 1``; a ring buffer's next slot holds an older episode); the next observation
    and ``terminated`` are that last row's, and the bootstrap discount is ``gamma`` to the
    number of rewards summed. These are stable-baselines3's ``NStepReplayBuffer`` numbers
    (tested); ``n_steps`` 1 is the plain one-step minibatch.

    Parameters
    ----------
    rows
        The replay rows ``(buffer_size, 2 k + ROW_FLAGS)``.
    stored
        Transitions written so far (the newest is row ``(stored - 1) % buffer_size``).
    index
        Sampled rows ``(batch,)``, each among the stored ones.
    n_steps
        Longest reward sum.
    gamma
        Discount factor.
    """
    k = (rows.shape[-1] - ROW_FLAGS) // 2
    if n_steps == 1:  # the one-step minibatch: one gather, no sums
        row = rows[index]
        return Batch(
            obs=row[:, :k],
            next_obs=row[:, k : 2 * k],
            action=row[:, 2 * k : 2 * k + 1],
            reward=row[:, 2 * k + 1],
            terminated=row[:, 2 * k + 2],
            discount=jnp.full(index.shape, gamma, jnp.float32),
            successor_obs=row[:, k : 2 * k],
        )
    size = rows.shape[0]
    offsets = jnp.arange(n_steps)
    seq = rows[(index[:, None] + offsets) % size]  # (batch, n_steps, width)
    age = (stored - 1 - index) % size  # rows from the sampled one to the newest
    stops = (seq[..., -1] > 0.5) | (offsets == age[:, None])
    last = jnp.where(stops.any(axis=1), jnp.argmax(stops, axis=1), n_steps - 1)
    mask = (offsets <= last[:, None]).astype(jnp.float32)
    powers = jnp.asarray(gamma, jnp.float32) ** offsets.astype(jnp.float32)
    final = jnp.take_along_axis(seq, last[:, None, None], axis=1)[:, 0]
    first = seq[:, 0]
    return Batch(
        obs=first[:, :k],
        next_obs=final[:, k : 2 * k],
        action=first[:, 2 * k : 2 * k + 1],
        reward=jnp.sum(seq[..., 2 * k + 1] * powers * mask, axis=1),
        terminated=final[:, 2 * k + 2],
        discount=jnp.asarray(gamma, jnp.float32) ** jnp.sum(mask, axis=1),
        successor_obs=first[:, k : 2 * k],
    )


def _sample(replay: Replay, stored: jax.Array, key: jax.Array, algo: AlgorithmConfig) -> Batch:
    size = jnp.minimum(stored, replay.rows.shape[0])
    index = jax.random.randint(key, (algo.batch_size,), 0, jnp.maximum(size, 1))
    return gather_n_step(replay.rows, stored, index, algo.n_steps, algo.gamma)


def train_step(config: TrainConfig, state: SeedState) -> SeedState:
    """One environment step of one seed, and the updates due after it."""
    timesteps = state.timesteps
    algo, shaping, env_config = config.algorithm, config.shaping, config.env
    spec = ObservationSpec.from_env(env_config)
    key, k_random, k_noise, k_env, k_reset, k_updates = jax.random.split(state.key, 6)
    # the action, in the actor's [-1, 1] scale
    random_action = 2.0 * jax.random.uniform(k_random, (1,), jnp.float64) - 1.0
    if algo.name == "sac":  # explores by sampling its Gaussian; no added noise
        normal = jax.random.normal(k_noise, (1, 1), jnp.float32)
        sampled = squashed_gaussian_sample(state.nets.actor, state.obs[None, :], normal)[0]
        scaled = jnp.where(
            timesteps < algo.learning_starts, random_action, sampled[0].astype(jnp.float64)
        )
        noise = state.noise
    else:
        policy_action = deterministic_action(state.nets.actor, state.obs[None, :])[0]
        scaled = jnp.where(
            timesteps < algo.learning_starts, random_action, policy_action.astype(jnp.float64)
        )
        noise = (
            state.noise
            + algo.ou_theta * (0.0 - state.noise) * algo.ou_dt
            + algo.ou_sigma * math.sqrt(algo.ou_dt) * jax.random.normal(k_noise, (1,), jnp.float64)
        )
        scaled = jnp.clip(scaled + noise, -1.0, 1.0)
    env, info = step_batch(env_config, state.env, env_action(scaled), sim_jax.draw_step(k_env, 1))
    sensed = follower_state(env)
    next_obs = spec.build(sensed)[0]
    unsafe = info["collision"][0] | info["grounding"][0]
    reward = shaped_reward(
        shaping, env_config.vessel, info["reward"], unsafe, sensed, info["power_rate_w_s"]
    )[0]
    terminated, truncated = info["terminated"][0], info["truncated"][0]
    done = terminated | truncated
    row = transition_row(state.obs, next_obs, scaled, reward, terminated, done)
    replay = Replay(rows=state.replay.rows.at[timesteps % algo.buffer_size].set(row))

    # a new episode where this one ended (a real branch: most steps skip the reset); the
    # noise restarts with it
    def restart(_: None) -> tuple[BatchState, jax.Array]:
        fresh = reset_batch(env_config, sim_jax.draw_reset(k_reset, 1))
        return fresh, spec.build(follower_state(fresh))[0]

    env, obs = jax.lax.cond(done, restart, lambda _: (env, next_obs), None)
    noise = jnp.where(done, 0.0, noise)
    timesteps = timesteps + 1
    carry = (state.nets, state.actor_opt, state.critic_opt, state.entropy, state.n_updates)

    def updates(carry: tuple) -> tuple:
        def one(i: jax.Array, carry: tuple) -> tuple:
            nets, actor_opt, critic_opt, entropy, n_updates = carry
            k_sample, k_target = jax.random.split(jax.random.fold_in(k_updates, i))
            batch = _sample(replay, timesteps, k_sample, algo)
            obs_noise = None
            if algo.spatial_smoothness > 0:
                # a key of its own, so that runs without the term keep their random stream
                k_obs = jax.random.fold_in(k_target, 1)
                obs_noise = jax.random.normal(k_obs, batch.obs.shape, jnp.float32)
            if algo.name == "sac":
                normals = jax.random.normal(k_target, (algo.batch_size, 2), jnp.float32)
                return sac_update(
                    algo, nets, actor_opt, critic_opt, entropy, n_updates, batch, normals, obs_noise
                )
            target_noise = jax.random.normal(k_target, (algo.batch_size, 1), jnp.float32)
            nets, actor_opt, critic_opt, n_updates = update(
                algo, nets, actor_opt, critic_opt, n_updates, batch, target_noise, obs_noise
            )
            return nets, actor_opt, critic_opt, entropy, n_updates

        return jax.lax.fori_loop(0, algo.gradient_steps, one, carry)

    due = (timesteps > algo.learning_starts) & (timesteps % algo.train_freq == 0)
    nets, actor_opt, critic_opt, entropy, n_updates = jax.lax.cond(
        due, updates, lambda carry: carry, carry
    )
    return SeedState(
        nets, actor_opt, critic_opt, replay, env, obs, noise, key, timesteps, n_updates, entropy
    )


@functools.lru_cache(maxsize=8)
def _compiled_chunk(config: TrainConfig, steps: int) -> Any:
    """``steps`` training steps of one seed, compiled (the state is donated)."""

    def run(state: SeedState) -> SeedState:
        def body(state: SeedState, _: None) -> tuple[SeedState, None]:
            return train_step(config, state), None

        return jax.lax.scan(body, state, None, length=steps)[0]

    return jax.jit(run, donate_argnums=0)


def train_chunk(config: TrainConfig, state: SeedState, steps: int) -> SeedState:
    """Advance one seed by ``steps`` environment steps (one compiled program per length).

    Every seed runs the same single-seed program, so its numbers never depend on which
    other seeds are trained beside it (a stacked, ``vmap``-ed program would: the stack
    width changes XLA's vectorisation and with it the rounding).
    """
    return _compiled_chunk(config, steps)(state)


@functools.lru_cache(maxsize=8)
def _compiled_evaluation(config: TrainConfig) -> Any:
    env_config = config.env
    spec = ObservationSpec.from_env(env_config)

    def evaluate_one(actor: Layers, draws: Any, normals: jax.Array) -> EpisodeSummary:
        actor = jax.tree_util.tree_map(lambda a: a.astype(jnp.float64), actor)

        def act(state: Any) -> jax.Array:
            obs = spec.build(state).astype(jnp.float64)  # as NumpyActor: float32 obs, float64
            return env_action(deterministic_action(actor, obs)[:, 0])

        return sim_jax.rollout_scan(env_config, act, draws, normals)

    return jax.jit(evaluate_one)


@functools.lru_cache(maxsize=8)
def _evaluation_draws(config: TrainConfig) -> tuple[Any, jax.Array]:
    run = config.run
    reset, normals = numpy_draws(config.env, run.eval_episodes, run.eval_seed)
    return jax.device_put((sim_jax.ResetDraws(*reset), normals))  # no compiled conversion


def evaluate(config: TrainConfig, state: SeedState) -> dict[str, float]:
    """A seed's actor on the held-back episodes (those of the numpy evaluation)."""
    draws, normals = _evaluation_draws(config)
    summary = _compiled_evaluation(config)(state.nets.actor, draws, normals)
    return summarise(EpisodeSummary(*(np.asarray(a) for a in summary)))


def numpy_actor(layers: Layers) -> NumpyActor:
    """An actor's layers (``SeedState.nets.actor``) as a numpy actor, float32 widened.

    The kept policy is :func:`deterministic_action`: of a SAC actor's last layer only the
    mean's row is kept.
    """
    last = len(layers) - 1
    return NumpyActor(
        tuple(
            np.asarray(w, np.float32)[: 1 if k == last else None].astype(np.float64)
            for k, (w, _) in enumerate(layers)
        ),
        tuple(
            np.asarray(b, np.float32)[: 1 if k == last else None].astype(np.float64)
            for k, (_, b) in enumerate(layers)
        ),
        ACTION_LOW,
        ACTION_HIGH,
    )


def _leaf_names(state: SeedState) -> list[str]:
    paths, _ = jax.tree_util.tree_flatten_with_path(state)
    return [jax.tree_util.keystr(path) for path, _ in paths]


def save_checkpoint(state: SeedState, folder: Path, extra: dict[str, Any]) -> None:
    """One seed's whole state as ``state.npz`` (named arrays) plus ``state.json``; no pickle."""
    tmp = folder.with_name(folder.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    leaves = jax.tree_util.tree_leaves(state)
    arrays = {f"a{i:04d}": np.asarray(leaf) for i, leaf in enumerate(leaves)}
    np.savez(tmp / "state.npz", **arrays)
    meta = {"format": "aisfollow-jax-checkpoint-v1", "leaves": _leaf_names(state), **extra}
    (tmp / "state.json").write_text(json.dumps(meta, indent=2))
    if folder.exists():
        shutil.rmtree(folder)
    os.replace(tmp, folder)


def restore_checkpoint(config: TrainConfig, seed: int, folder: Path) -> tuple[SeedState, dict]:
    """A seed's state from :func:`save_checkpoint` (its structure from a fresh ``init_seed``).

    Raises
    ------
    ConfigError
        Naming the folder, for a checkpoint that is missing, tampered with or of another
        config.
    """
    with named_config_errors(folder, "checkpoint cannot be restored"):
        return _restore(config, seed, folder)


def _restore(config: TrainConfig, seed: int, folder: Path) -> tuple[SeedState, dict]:
    template = init_seed(config, seed)
    meta = json.loads((folder / "state.json").read_text())
    names = _leaf_names(template)
    if meta.get("format") != "aisfollow-jax-checkpoint-v1" or meta.get("leaves") != names:
        raise ConfigError(
            f"{folder}: not a JAX checkpoint of this config (format or state layout differs)"
        )
    with np.load(folder / "state.npz", allow_pickle=False) as data:
        leaves = [data[f"a{i:04d}"] for i in range(len(names))]
    treedef = jax.tree_util.tree_structure(template)
    shapes = [np.shape(leaf) for leaf in jax.tree_util.tree_leaves(template)]
    if [leaf.shape for leaf in leaves] != shapes:
        raise ConfigError(f"{folder}: array shapes differ from this config's")
    if not all(
        np.isfinite(leaf).all() for leaf in leaves if np.issubdtype(leaf.dtype, np.floating)
    ):
        raise ConfigError(f"{folder}: the checkpoint holds non-finite values")
    state = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(leaf) for leaf in leaves])
    return state, meta
