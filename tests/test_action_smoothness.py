"""The actor's action-smoothness and pre-activation terms (issue 17): config, loss, wiring.

The compiled training step with all three terms on runs in tests/test_jax_training.py (its
run folder test); that the n-step minibatch carries the one-step successor is checked there
too.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ais_follow.errors import ConfigError
from ais_follow.rl.config import AlgorithmConfig, TrainConfig, load_train_config
from ais_follow.rl.job import train
from ais_follow.sim.observation import ObservationSpec
from ais_follow.sim.simulator import EnvConfig

jax = pytest.importorskip("jax", reason="the JAX backend needs the 'jax' extra")
jt = pytest.importorskip("ais_follow.rl.jax_backend")
jnp = jax.numpy

K = ObservationSpec.from_env(EnvConfig()).size
"""Observations of the default environment (the study's seven)."""


def _linear_actor(weight: np.ndarray) -> tuple:
    """One layer, tanh output: ``pi(s) = tanh(weight . s)``."""
    return ((jnp.asarray(weight[None, :], jnp.float32), jnp.zeros(1, jnp.float32)),)


def test_the_config_checks_the_weights_and_reads_them_from_toml(tmp_path: Path) -> None:
    for field in ("temporal_smoothness", "spatial_smoothness", "preactivation_penalty"):
        for bad in (-0.5, float("nan"), float("inf")):
            with pytest.raises(ConfigError, match=field):
                AlgorithmConfig(**{field: bad})
    for bad in (0.0, -0.1, float("nan")):
        with pytest.raises(ConfigError, match="smoothness_noise"):
            AlgorithmConfig(smoothness_noise=bad)
    for bad in (0.0, 1.5, 3.0):
        with pytest.raises(ConfigError, match="smoothness_exponent"):
            AlgorithmConfig(smoothness_exponent=bad)
    assert not AlgorithmConfig().extends_actor_loss
    path = tmp_path / "train.toml"
    path.write_text("[algorithm]\ntemporal_smoothness = 2.0\nsmoothness_noise = 0.1\n")
    algo = load_train_config(path).algorithm
    assert (algo.temporal_smoothness, algo.spatial_smoothness, algo.smoothness_noise) == (
        2.0,
        0.0,
        0.1,
    )
    assert algo.extends_actor_loss


@pytest.mark.parametrize("term", ["spatial_smoothness", "preactivation_penalty"])
def test_stable_baselines3_refuses_the_terms_before_training(tmp_path: Path, term: str) -> None:
    config = TrainConfig(algorithm=AlgorithmConfig(**{term: 1.0}))
    with pytest.raises(ConfigError, match="JAX backend only"):
        train(config, tmp_path / "run", [0], backend="sb3")
    assert not (tmp_path / "run").exists()
    from ais_follow.rl.sb3_backend import make_model

    with pytest.raises(ConfigError, match="JAX backend only"):
        make_model(config, 0)


def test_the_penalty_is_the_weighted_mean_change_of_action() -> None:
    rng = np.random.default_rng(0)
    weight = rng.normal(0, 1, K)
    actor = _linear_actor(weight)
    obs, later, noise = rng.normal(0, 1, (3, 64, K)).astype(np.float32)
    now = jt.mlp(actor, jnp.asarray(obs), "tanh")
    plain = AlgorithmConfig()
    assert float(jt.smoothness_penalty(plain, actor, obs, now, later, None)) == 0.0
    algo = AlgorithmConfig(temporal_smoothness=2.0, spatial_smoothness=0.5, smoothness_noise=0.1)
    got = float(jt.smoothness_penalty(algo, actor, obs, now, later, noise))
    action = np.tanh(obs @ weight)
    temporal = np.mean(np.abs(action - np.tanh(later @ weight)))
    spatial = np.mean(np.abs(action - np.tanh((obs + 0.1 * noise) @ weight)))
    assert got == pytest.approx(2.0 * temporal + 0.5 * spatial, rel=1e-5)
    squared = float(
        jt.smoothness_penalty(replace(algo, smoothness_exponent=2.0), actor, obs, now, later, noise)
    )
    temporal = np.mean((action - np.tanh(later @ weight)) ** 2)
    spatial = np.mean((action - np.tanh((obs + 0.1 * noise) @ weight)) ** 2)
    assert squared == pytest.approx(2.0 * temporal + 0.5 * spatial, rel=1e-5)
    with pytest.raises(ValueError, match="obs_noise"):
        jt.smoothness_penalty(algo, actor, obs, now, later, None)


def test_the_preactivation_cost_is_the_weighted_mean_square_before_the_tanh() -> None:
    rng = np.random.default_rng(3)
    weight = rng.normal(0, 4, K)
    obs = rng.normal(0, 1, (64, K)).astype(np.float32)
    algo = AlgorithmConfig(preactivation_penalty=0.01)
    preactivation = jt.mlp(_linear_actor(weight), jnp.asarray(obs), "linear")
    got = float(jt.preactivation_cost(algo, preactivation))
    assert got == pytest.approx(0.01 * np.mean((obs @ weight) ** 2), rel=1e-5)


def _batch(rng: np.random.Generator, obs: np.ndarray, next_obs: np.ndarray) -> object:
    """A minibatch of ``obs -> next_obs`` with random actions and rewards."""
    size = len(obs)
    return jt.Batch(
        obs=jnp.asarray(obs),
        next_obs=jnp.asarray(next_obs),
        action=jnp.asarray(rng.uniform(-1, 1, (size, 1)), jnp.float32),
        reward=jnp.asarray(rng.normal(0, 1, size), jnp.float32),
        terminated=jnp.zeros(size, jnp.float32),
        discount=jnp.full(size, 0.99, jnp.float32),
    )


def _updated_actor(
    algo: AlgorithmConfig,
    batch: object,
    steps: int,
    output_shift: float = 0.0,
    obs_noise: object = None,
) -> tuple:
    """The actor of seed 0 (its output bias shifted by ``output_shift``) after ``steps``
    updates on one minibatch."""
    nets = jt.init_seed(TrainConfig(algorithm=algo), 0).nets
    *hidden, (w, b) = nets.actor
    nets = nets._replace(actor=(*hidden, (w, b + output_shift)))
    opt = jt.optimiser(algo)
    actor_opt, critic_opt = opt.init(nets.actor), opt.init(nets.critics)
    n_updates = jnp.zeros((), jnp.int64)
    step = jax.jit(lambda *a: jt.update(algo, *a))
    target_noise = jnp.zeros((batch.obs.shape[0], 1), jnp.float32)
    for _ in range(steps):
        nets, actor_opt, critic_opt, n_updates = step(
            nets, actor_opt, critic_opt, n_updates, batch, target_noise, obs_noise
        )
    return nets.actor


def test_the_preactivation_term_brings_a_saturated_actor_back_through_the_update() -> None:
    """An actor stuck at zero power (output bias -10) gets its gradient back with the term."""
    rng = np.random.default_rng(4)
    obs = rng.normal(0, 1, (64, K)).astype(np.float32)
    batch = _batch(rng, obs, obs)

    def output_after(algo: AlgorithmConfig) -> float:
        actor = _updated_actor(algo, batch, 200, output_shift=-10.0)
        return float(jnp.mean(jt.mlp(actor, batch.obs, "linear")))

    algo = AlgorithmConfig(batch_size=64, learning_starts=0)
    stuck = output_after(algo)
    freed = output_after(replace(algo, preactivation_penalty=0.1))
    assert stuck < -9.0  # the critic alone cannot move a saturated actor
    assert freed > -5.0


def _actor_change_after_updates(algo: AlgorithmConfig, batch: object, steps: int) -> float:
    """Mean |pi(s) - pi(s')| after ``steps`` updates on one minibatch."""
    noise = jnp.asarray(np.random.default_rng(2).normal(0, 1, batch.obs.shape), jnp.float32)
    actor = _updated_actor(algo, batch, steps, obs_noise=noise)
    now = jt.mlp(actor, batch.obs, "tanh")
    later = jt.mlp(actor, batch.next_obs, "tanh")  # no successor_obs: next_obs is it
    return float(jnp.mean(jnp.abs(now - later)))


def test_the_temporal_term_makes_the_actor_smoother_through_the_update() -> None:
    """Same minibatch, same start: the update with the term leaves pi(s) nearer pi(s')."""
    rng = np.random.default_rng(1)
    size = 64
    obs = rng.normal(0, 1, (size, K)).astype(np.float32)
    batch = _batch(rng, obs, obs + rng.normal(0, 1, obs.shape).astype(np.float32))
    algo = AlgorithmConfig(batch_size=size, learning_starts=0)
    plain = _actor_change_after_updates(algo, batch, 200)
    smooth = _actor_change_after_updates(replace(algo, temporal_smoothness=5.0), batch, 200)
    assert plain > 0.02  # the actor does react to the change of observation
    assert smooth < 0.2 * plain  # 0.0385 -> 0.0005 when written
