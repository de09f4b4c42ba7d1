"""SAC on both backends: one JAX update as stable-baselines3's, the kept policy, checkpoints.

No timing here (that is ``benchmarks/train.py``).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ais_follow.errors import ConfigError
from ais_follow.rl.config import AlgorithmConfig, RunConfig, TrainConfig
from ais_follow.rl.policy import load_policy
from ais_follow.sim.observation import ObservationSpec
from ais_follow.sim.simulator import EnvConfig
from tests.conftest import random_minibatch

jax = pytest.importorskip("jax", reason="the JAX backend needs the 'jax' extra")
jt = pytest.importorskip("ais_follow.rl.jax_backend")
jnp = jax.numpy

SAC_SMALL = TrainConfig(
    algorithm=AlgorithmConfig(name="sac", learning_starts=200, buffer_size=5000),
    run=RunConfig(total_steps=1500, eval_every=500, eval_episodes=10, checkpoint_every=500),
)


def _linear(modules: object) -> list:
    import torch

    return [m for m in modules if isinstance(m, torch.nn.Linear)]


def _pair(m: object) -> tuple:
    return (jnp.asarray(m.weight.detach().numpy()), jnp.asarray(m.bias.detach().numpy()))


def _sb3_sac_networks(model: object) -> object:
    """SB3's SAC networks as the JAX backend holds them: mean and log std as one last layer."""
    hidden = tuple(_pair(m) for m in _linear(model.actor.latent_pi))
    mu, log_std = model.actor.mu, model.actor.log_std
    head = (
        jnp.concatenate([_pair(mu)[0], _pair(log_std)[0]]),
        jnp.concatenate([_pair(mu)[1], _pair(log_std)[1]]),
    )
    actor = (*hidden, head)

    def critics(critic: object) -> tuple:
        return tuple(tuple(_pair(m) for m in _linear(q)) for q in critic.q_networks)

    return jt.Networks(actor, critics(model.critic), actor, critics(model.critic_target))


def _assert_close(got: object, want: object) -> None:
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("learned", [True, False])
def test_a_sac_update_matches_stable_baselines3(learned: bool) -> None:
    """From the same weights, minibatches and draws: coefficient, critics, actor and targets.

    Three updates, so that the entropy coefficient's change reaches the critics' target and
    the actor's loss; the minibatches carry n-step discounts.
    """
    import torch
    from stable_baselines3.common.logger import Logger
    from torch.distributions.utils import _standard_normal

    from ais_follow.rl.sb3_backend import make_model

    algo = AlgorithmConfig(
        name="sac",
        learning_starts=0,
        batch_size=32,
        tau=0.05,
        gamma=0.97,
        entropy_coefficient=0.3,
        learn_entropy_coefficient=learned,
        target_entropy=-0.5,
    )
    config = TrainConfig(algorithm=algo, env=EnvConfig(time_gap_observation=True))
    model = make_model(config, seed=0)
    model.set_logger(Logger(folder=None, output_formats=[]))
    nets = _sb3_sac_networks(model)
    opt = jt.optimiser(algo)
    actor_opt, critic_opt = opt.init(nets.actor), opt.init(nets.critics)
    entropy = jax.device_put(jt.initial_entropy(algo))
    n_updates = jnp.zeros((), jnp.int64)
    rng = np.random.default_rng(1)
    size = ObservationSpec.from_env(config.env).size
    for update in range(3):
        batch, samples = random_minibatch(rng, size, algo.gamma)
        model.replay_buffer.sample = lambda *_, s=samples, **__: s
        # SAC's draws in train(): the actions for the observations, then for the next ones
        torch.manual_seed(100 + update)
        first = _standard_normal((32, 1), dtype=torch.float32, device="cpu")
        second = _standard_normal((32, 1), dtype=torch.float32, device="cpu")
        normals = torch.cat([first, second], dim=1).numpy()
        torch.manual_seed(100 + update)
        model.train(gradient_steps=1, batch_size=32)
        nets, actor_opt, critic_opt, entropy, n_updates = jt.sac_update(
            algo,
            nets,
            actor_opt,
            critic_opt,
            entropy,
            n_updates,
            jt.Batch(*(None if a is None else jnp.asarray(a) for a in batch)),
            jnp.asarray(normals),
        )
        want = _sb3_sac_networks(model)
        _assert_close(nets.actor, want.actor)
        _assert_close(nets.critics, want.critics)
        _assert_close(nets.critics_target, want.critics_target)
        coef = np.exp(np.asarray(entropy.log_coef))
        if learned:
            np.testing.assert_allclose(coef, np.exp(model.log_ent_coef.detach().numpy()), 1e-6)
        else:
            assert model.ent_coef_optimizer is None
            np.testing.assert_allclose(coef, 0.3, rtol=1e-6)  # kept as it was set
    assert int(n_updates) == model._n_updates == 3
    assert bool(abs(coef[0] - 0.3) > 1e-4) == learned  # a learned coefficient moved


def test_the_kept_sac_policy_is_the_gaussians_mean_through_the_tanh() -> None:
    """Both backends keep ``tanh(mean)``: SB3's ``predict(deterministic=True)``, JAX's."""
    from ais_follow.rl.sb3_backend import actor_from_model, make_model

    config = TrainConfig(algorithm=AlgorithmConfig(name="sac"))
    model = make_model(config, seed=3)
    actor = actor_from_model(model)
    assert actor.weights[-1].shape[0] == 1  # the log std's row is not part of the policy
    rng = np.random.default_rng(4)
    obs = rng.normal(0, 1, (20, actor.input_size)).astype(np.float32)
    predicted, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(actor(obs).reshape(predicted.shape), predicted, atol=1e-6)
    # the JAX actor of the same weights keeps the same policy
    layers = _sb3_sac_networks(model).actor
    from_jax = jt.numpy_actor(layers)
    np.testing.assert_allclose(from_jax(obs), actor(obs), rtol=1e-6, atol=1e-7)
    deterministic = jt.env_action(jt.deterministic_action(layers, jnp.asarray(obs)))[:, 0]
    np.testing.assert_allclose(np.asarray(deterministic), actor(obs).ravel(), atol=1e-6)


def test_sac_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match="entropy_coefficient"):
        AlgorithmConfig(name="sac", entropy_coefficient=0.0)
    with pytest.raises(ConfigError, match="target_entropy"):
        AlgorithmConfig(name="sac", target_entropy=float("nan"))
    with pytest.raises(ConfigError, match="ddpg"):
        AlgorithmConfig(name="ppo")


def test_an_sb3_sac_checkpoint_restores_its_entropy_coefficient(tmp_path: Path) -> None:
    """Weights, optimisers and the learned coefficient come back; nothing is unpickled."""
    from ais_follow.rl.sb3_backend import make_model, restore_checkpoint, save_checkpoint

    algo = AlgorithmConfig(name="sac", learning_starts=50, buffer_size=1000, batch_size=16)
    config = TrainConfig(algorithm=algo)
    model = make_model(config, seed=0)
    model.learn(300)
    coef = float(model.log_ent_coef.detach())
    assert coef != 0.0  # learned away from log(1)
    save_checkpoint(model, tmp_path / "ckpt", {})
    fresh = make_model(config, seed=1)
    restore_checkpoint(fresh, tmp_path / "ckpt")
    assert float(fresh.log_ent_coef.detach()) == coef
    assert fresh.ent_coef_optimizer.param_groups[0]["params"][0] is fresh.log_ent_coef
    assert fresh.ent_coef_optimizer.state_dict()["state"][0]["step"] > 0
    obs = np.random.default_rng(0).normal(0, 1, (5, fresh.observation_space.shape[0]))
    np.testing.assert_array_equal(
        fresh.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )
    assert fresh.num_timesteps == model.num_timesteps == 300


def test_a_jax_sac_run_keeps_a_one_output_policy_and_resumes(tmp_path: Path) -> None:
    """A short JAX SAC run: its policy acts as the trained actor's mean; its checkpoint's
    state (with the entropy coefficient) restores exactly."""
    from ais_follow.rl.job import train

    results = train(SAC_SMALL, tmp_path, [0], backend="jax")
    assert results[0]["steps"] == SAC_SMALL.run.total_steps
    policy = load_policy(tmp_path)  # one seed: the run folder is out itself
    assert policy.weights[-1].shape[0] == 1
    checkpoints = sorted((tmp_path / "checkpoints").glob("step_*"))
    state, _ = jt.restore_checkpoint(SAC_SMALL, 0, checkpoints[-1])
    assert state.entropy is not None
    coef = float(np.exp(np.asarray(state.entropy.log_coef))[0])
    assert coef != pytest.approx(1.0, abs=1e-3)  # learned for 1 300 updates
    # the trained actor, exported, acts as the compiled policy (tanh of the mean)
    obs = np.random.default_rng(2).normal(0, 1, (8, policy.input_size))
    mean_action = jt.env_action(jt.deterministic_action(state.nets.actor, jnp.asarray(obs)))
    np.testing.assert_allclose(
        jt.numpy_actor(state.nets.actor)(obs), np.asarray(mean_action)[:, 0], rtol=1e-5
    )
    jt.save_checkpoint(state, tmp_path / "copy", {})
    again, _ = jt.restore_checkpoint(SAC_SMALL, 0, tmp_path / "copy")
    for a, b in zip(
        jax.tree_util.tree_leaves(again), jax.tree_util.tree_leaves(state), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # a DDPG config cannot restore a SAC checkpoint: the state's layout differs
    with pytest.raises(ConfigError, match="copy"):
        jt.restore_checkpoint(replace(SAC_SMALL, algorithm=AlgorithmConfig()), 0, tmp_path / "copy")
