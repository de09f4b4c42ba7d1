"""The stable-baselines3 backend: DDPG/TD3/SAC model, numpy actor, pickle-free checkpoints."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ais_follow.errors import ConfigError, named_config_errors
from ais_follow.rl.config import MAX_STEPS, ShapingConfig, TrainConfig
from ais_follow.rl.policy import NumpyActor
from ais_follow.rl.shaping import shaped_reward
from ais_follow.sim.env import VesselFollowingEnv
from ais_follow.sim.simulator import sensed_after_step


class ShapedReward(gym.Wrapper):
    """Learn from :func:`ais_follow.rl.shaping.shaped_reward` (``info`` keeps the raw terms)."""

    def __init__(self, env: gym.Env, shaping: ShapingConfig) -> None:
        super().__init__(env)
        self.shaping = shaping

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the wrapped env and shape its reward."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        state = sensed_after_step(info)
        unsafe = np.asarray([bool(info["collision"] or info["grounding"])])
        vessel = self.env.unwrapped.config.vessel
        rate = np.asarray([info["power_rate_w_s"]], float)
        shaped = shaped_reward(self.shaping, vessel, np.asarray([reward]), unsafe, state, rate)
        return obs, float(shaped[0]), terminated, truncated, info


def actor_from_model(model: Any) -> NumpyActor:
    """The SB3 actor as a numpy actor.

    DDPG and TD3: ``mu`` (Linear-ReLU-...-Linear-Tanh). SAC: ``latent_pi`` (Linear-ReLU-...)
    and ``mu`` (Linear), the mean of its Gaussian, which the tanh squashes: the policy SAC
    keeps (``deterministic=True``).
    """
    from stable_baselines3 import SAC

    sac = isinstance(model, SAC)
    modules = [*model.actor.latent_pi, model.actor.mu] if sac else list(model.actor.mu)
    linear = [m for m in modules if hasattr(m, "weight")]
    weights = tuple(m.weight.detach().cpu().numpy().astype(np.float64) for m in linear)
    biases = tuple(m.bias.detach().cpu().numpy().astype(np.float64) for m in linear)
    space = model.action_space
    return NumpyActor(weights, biases, float(space.low[0]), float(space.high[0]))


SMOOTHNESS_SB3 = (
    "[algorithm] temporal_smoothness, spatial_smoothness and preactivation_penalty are "
    "implemented in the JAX backend only: train with --backend jax, or set them to 0"
)
"""Why a config with terms added to the actor's loss cannot train on stable-baselines3."""


def make_model(config: TrainConfig, seed: int, env: gym.Env | None = None) -> Any:
    """The SB3 DDPG model of ``config`` on the training env (or on ``env``, for benchmarks).

    Parameters
    ----------
    config
        Training settings (algorithm, shaping, environment).
    seed
        Seed of the model and the environment.
    env
        Another environment with the same spaces; ``None``: the shaped training env.
    """
    import torch
    from stable_baselines3 import DDPG, SAC, TD3
    from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

    torch.set_num_threads(1)
    algo = config.algorithm
    if algo.extends_actor_loss:
        raise ConfigError(SMOOTHNESS_SB3)
    if env is None:
        env = ShapedReward(VesselFollowingEnv(config.env), config.shaping)
    noise = OrnsteinUhlenbeckActionNoise(
        mean=np.zeros(1), sigma=np.full(1, algo.ou_sigma), theta=algo.ou_theta, dt=algo.ou_dt
    )
    extra: dict[str, Any] = {"action_noise": noise}
    if algo.name == "td3":
        extra |= {
            "policy_delay": algo.policy_delay,
            "target_policy_noise": algo.target_policy_noise,
            "target_noise_clip": algo.target_noise_clip,
        }
    if algo.name == "sac":  # explores by sampling its Gaussian: no added noise
        coef = algo.entropy_coefficient
        extra = {
            "ent_coef": f"auto_{coef!r}" if algo.learn_entropy_coefficient else coef,
            "target_entropy": algo.target_entropy,
        }
    return {"ddpg": DDPG, "td3": TD3, "sac": SAC}[algo.name](
        "MlpPolicy",
        env,
        learning_rate=algo.learning_rate,
        buffer_size=algo.buffer_size,
        learning_starts=algo.learning_starts,
        batch_size=algo.batch_size,
        tau=algo.tau,
        gamma=algo.gamma,
        train_freq=algo.train_freq,
        gradient_steps=algo.gradient_steps,
        n_steps=algo.n_steps,
        policy_kwargs={"net_arch": list(algo.hidden), "activation_fn": torch.nn.ReLU},
        seed=seed,
        device="cpu",
        verbose=0,
        **extra,
    )


REPLAY_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
"""The replay buffer's arrays saved in a checkpoint's ``replay.npz``."""


def save_checkpoint(model: Any, folder: Path, extra: dict[str, Any]) -> None:
    """Weights (safetensors), optimisers (weights-only torch), replay buffer and noise (npz)."""
    import torch
    from safetensors.torch import save_file

    tmp = folder.with_name(folder.name + ".tmp")
    tmp.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.policy.state_dict().items()}
    save_file(state, str(tmp / "policy_state.safetensors"))
    optimizers = {
        "actor": model.actor.optimizer.state_dict(),
        "critic": model.critic.optimizer.state_dict(),
    }
    if getattr(model, "ent_coef_optimizer", None) is not None:  # SAC's learned coefficient
        optimizers["entropy"] = model.ent_coef_optimizer.state_dict()
        optimizers["log_ent_coef"] = model.log_ent_coef.detach().cpu().clone()
    torch.save(optimizers, tmp / "optimizers.pt")
    buffer = model.replay_buffer
    np.savez(tmp / "replay.npz", **{name: getattr(buffer, name) for name in REPLAY_ARRAYS})
    meta = {
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(model._n_updates),
        "buffer_pos": int(buffer.pos),
        "buffer_full": bool(buffer.full),
        "noise_prev": [] if model.action_noise is None else model.action_noise.noise_prev.tolist(),
        **extra,
    }
    (tmp / "state.json").write_text(json.dumps(meta, indent=2))
    if folder.exists():
        import shutil

        shutil.rmtree(folder)
    os.replace(tmp, folder)


def restore_checkpoint(model: Any, folder: Path) -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint` into ``model`` (no pickle).

    Raises
    ------
    ConfigError
        Naming the checkpoint folder, for a file that is missing, tampered with or does not
        fit the model (shapes, counts out of range).
    """
    with named_config_errors(folder, "checkpoint cannot be restored"):
        return _restore(model, folder)


def _checked_meta(folder: Path, model: Any) -> dict[str, Any]:
    """The checkpoint's ``state.json``, its counters checked against the model."""
    meta = json.loads((folder / "state.json").read_text())
    size = model.replay_buffer.buffer_size
    checks = {
        "num_timesteps": lambda v: type(v) is int and 0 <= v <= MAX_STEPS,
        "n_updates": lambda v: type(v) is int and 0 <= v <= MAX_STEPS,
        "buffer_pos": lambda v: type(v) is int and 0 <= v < size,
        "buffer_full": lambda v: type(v) is bool,
        "noise_prev": lambda v: isinstance(v, list) and np.isfinite(np.asarray(v, float)).all(),
    }
    for key, ok in checks.items():
        if key not in meta or not ok(meta[key]):
            raise ConfigError(f"{folder / 'state.json'}: {key} = {meta.get(key)!r} is not valid")
    return meta


def _restore(model: Any, folder: Path) -> dict[str, Any]:
    import torch
    from safetensors.torch import load_file

    meta = _checked_meta(folder, model)
    model.policy.load_state_dict(load_file(str(folder / "policy_state.safetensors")))
    optimizers = torch.load(folder / "optimizers.pt", weights_only=True)
    model.actor.optimizer.load_state_dict(optimizers["actor"])
    model.critic.optimizer.load_state_dict(optimizers["critic"])
    if getattr(model, "ent_coef_optimizer", None) is not None:
        if "entropy" not in optimizers or "log_ent_coef" not in optimizers:
            raise ConfigError(f"{folder}: no entropy coefficient saved for this SAC model")
        with torch.no_grad():  # in place: the optimiser holds this tensor
            model.log_ent_coef.copy_(optimizers["log_ent_coef"])
        model.ent_coef_optimizer.load_state_dict(optimizers["entropy"])
    data = np.load(folder / "replay.npz", allow_pickle=False)
    buffer = model.replay_buffer
    for name in REPLAY_ARRAYS:
        getattr(buffer, name)[...] = data[name]
    buffer.pos, buffer.full = meta["buffer_pos"], meta["buffer_full"]
    model.num_timesteps = meta["num_timesteps"]
    model._n_updates = meta["n_updates"]
    if model.action_noise is not None:
        model.action_noise.noise_prev = np.asarray(meta["noise_prev"])
    return meta
