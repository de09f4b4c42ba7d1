"""DDPG training on ``aisfollow/VesselFollowing-v0`` with stable-baselines3.

The study's settings are the default (``configs/paper.toml``). A run folder holds
``config.toml`` (the effective settings), ``progress.csv`` (periodic evaluation on held-back
episodes), ``curve.png``, ``policy.safetensors`` + ``policy.json`` (the best policy by the
safety-first rule: fewest collisions and groundings, then the highest mean return) and
``checkpoints/`` (weights, optimiser states, replay buffer and noise state, none pickled), from
which ``resume`` continues an interrupted run.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import tomli_w

from ais_follow import __version__
from ais_follow.atomic import atomic_path, write_json_atomic, write_text_atomic
from ais_follow.configs import from_dict, read_toml, to_dict
from ais_follow.errors import ConfigError
from ais_follow.reward.function import RewardConfig
from ais_follow.rl.policy import NumpyActor, save_policy
from ais_follow.sim.env import VesselFollowingEnv
from ais_follow.sim.simulator import EnvConfig, FollowingSimulator


@dataclass(frozen=True)
class AlgorithmConfig:
    """DDPG hyperparameters (the study's Table 1 by default), or TD3's.

    Parameters
    ----------
    name
        ``ddpg`` (the study's) or ``td3`` (stable-baselines3's TD3: twin critics, delayed
        actor updates, target policy smoothing; the other settings as given here).
    gamma
        Discount factor.
    batch_size
        Minibatch size.
    buffer_size
        Replay buffer capacity, transitions.
    learning_rate
        Adam learning rate of actor and critic.
    tau
        Soft target update rate.
    ou_theta, ou_sigma, ou_dt
        Ornstein-Uhlenbeck exploration noise, in the actor's [-1, 1] output scale.
    hidden
        Hidden layer widths (ReLU) of actor and critic.
    learning_starts
        Transitions collected before learning starts.
    train_freq, gradient_steps
        Update every ``train_freq`` steps with ``gradient_steps`` gradient steps.
    policy_delay, target_policy_noise, target_noise_clip
        TD3 only: actor update every ``policy_delay`` critic updates; Gaussian noise
        (standard deviation, clip) on the target actions, in the actor's [-1, 1] scale.
    """

    name: str = "ddpg"
    gamma: float = 0.95
    batch_size: int = 32
    buffer_size: int = 100_000
    learning_rate: float = 1e-3
    tau: float = 0.001
    ou_theta: float = 0.15
    ou_sigma: float = 0.2
    ou_dt: float = 1.0
    hidden: tuple[int, ...] = (32, 32)
    learning_starts: int = 1000
    train_freq: int = 1
    gradient_steps: int = 1
    policy_delay: int = 2
    target_policy_noise: float = 0.2
    target_noise_clip: float = 0.5

    def __post_init__(self) -> None:
        if self.name not in ("ddpg", "td3"):
            raise ConfigError(f"algorithm name must be ddpg or td3, got {self.name!r}")
        if self.policy_delay < 1 or self.target_policy_noise < 0 or self.target_noise_clip < 0:
            raise ConfigError("policy_delay must be at least 1 and the target noise >= 0")
        if not 0 < self.gamma <= 1:
            raise ConfigError(f"gamma must be in (0, 1], got {self.gamma}")
        if not 0 < self.tau <= 1:
            raise ConfigError(f"tau must be in (0, 1], got {self.tau}")
        for name in ("batch_size", "buffer_size", "train_freq", "gradient_steps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1")
        if not self.learning_rate > 0 or self.ou_sigma < 0 or self.ou_theta < 0:
            raise ConfigError("learning_rate must be positive and the noise parameters >= 0")
        if not self.hidden or min(self.hidden) < 1:
            raise ConfigError(f"hidden must be a list of positive widths, got {self.hidden}")


@dataclass(frozen=True)
class ShapingConfig:
    """Reward shaping on top of the study's reward (identity by default).

    Parameters
    ----------
    reward_scale
        The reward the agent learns from is multiplied by this.
    collision_penalty
        Subtracted (after scaling) on collision or grounding.
    """

    reward_scale: float = 1.0
    collision_penalty: float = 0.0


@dataclass(frozen=True)
class RunConfig:
    """Length, evaluation and checkpoint schedule of a run.

    Parameters
    ----------
    total_steps
        Environment steps to train for.
    eval_every
        Steps between evaluations on the held-back episodes.
    eval_episodes
        Held-back episodes per evaluation.
    eval_seed
        Seed of the held-back episodes (never used in training).
    checkpoint_every
        Steps between checkpoints.
    max_rms_power_rate_w_s
        Comfort limit of the best-policy rule: among equally safe evaluations, those with an
        RMS power change rate above this (W/s) rank after those within it (default: none).
    """

    total_steps: int = 100_000
    eval_every: int = 10_000
    eval_episodes: int = 100
    eval_seed: int = 1_000_000
    checkpoint_every: int = 20_000
    max_rms_power_rate_w_s: float = math.inf

    def __post_init__(self) -> None:
        for name in ("total_steps", "eval_every", "eval_episodes", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1")
        if not self.max_rms_power_rate_w_s > 0:
            raise ConfigError("max_rms_power_rate_w_s must be positive")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs."""

    algorithm: AlgorithmConfig = field(default_factory=AlgorithmConfig)
    shaping: ShapingConfig = field(default_factory=ShapingConfig)
    run: RunConfig = field(default_factory=RunConfig)
    env: EnvConfig = field(default_factory=EnvConfig)


def load_train_config(
    path: str | Path | None = None, reward: RewardConfig | None = None
) -> TrainConfig:
    """Read a training config (``[algorithm]``, ``[shaping]``, ``[run]``, ``[env]`` tables).

    Parameters
    ----------
    path
        TOML file; ``None``: the study's settings.
    reward
        Reward parameters (from ``reward.toml``) to put into the environment.
    """
    config = TrainConfig() if path is None else from_dict(TrainConfig, read_toml(path), str(path))
    if reward is not None:
        config = replace(config, env=replace(config.env, reward=reward))
    return config


def load_run_env(folder: str | Path) -> EnvConfig | None:
    """The environment a run (or shipped model) folder was trained on, from its ``config.toml``.

    Returns ``None`` when the folder has no ``config.toml``.
    """
    path = Path(folder) / "config.toml"
    if not path.exists():
        return None
    raw = read_toml(path)
    raw.pop("seed", None)
    return from_dict(TrainConfig, raw, str(path)).env


class ShapedReward(gym.Wrapper):
    """Scale the reward and penalise collisions and groundings (``info`` keeps the raw terms)."""

    def __init__(self, env: gym.Env, shaping: ShapingConfig) -> None:
        super().__init__(env)
        self.shaping = shaping

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the wrapped env and shape its reward."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        shaped = reward * self.shaping.reward_scale
        if info["collision"] or info["grounding"]:
            shaped -= self.shaping.collision_penalty
        return obs, float(shaped), terminated, truncated, info


def evaluate(
    policy: Callable[[np.ndarray], np.ndarray], env_config: EnvConfig, episodes: int, seed: int
) -> dict[str, float]:
    """Run ``episodes`` held-back episodes at once (batched) and summarise them.

    Returns
    -------
    dict
        ``mean_return`` (the study's reward, unshaped), ``collisions``, ``groundings``,
        ``min_gap_m``, ``min_time_gap_s``, ``rms_power_rate_w_s`` (all over the episodes; the
        power rate leaves out the first step, whose change is from the study's ``P_0 = 0``).
    """
    rng = np.random.default_rng(seed)
    sim = FollowingSimulator(env_config, n=episodes)
    obs = sim.reset(rng)
    alive = np.ones(episodes, bool)
    returns = np.zeros(episodes)
    collisions = np.zeros(episodes, bool)
    groundings = np.zeros(episodes, bool)
    min_gap, min_time_gap = np.inf, np.inf
    power_rate_sq, count = 0.0, 0
    previous_power = np.zeros(episodes)
    for step in range(env_config.episode_steps):
        obs, info = sim.step(policy(obs), rng)
        returns += np.where(alive, info["reward"], 0.0)
        collisions |= alive & info["collision"]
        groundings |= alive & info["grounding"]
        if alive.any():
            min_gap = min(min_gap, float(info["gap_m"][alive].min()))
            t = info["time_gap_s"][alive]
            if np.isfinite(t).any():
                min_time_gap = min(min_time_gap, float(np.nanmin(t)))
            if step > 0:  # the first step's change is from the study's P_0 = 0
                rate = (info["power_w"] - previous_power)[alive] / env_config.dt_s
                power_rate_sq += float((rate**2).sum())
                count += int(alive.sum())
        previous_power = info["power_w"]
        alive &= ~info["terminated"]
        if not alive.any():
            break
    return {
        "mean_return": float(returns.mean()),
        "collisions": int(collisions.sum()),
        "groundings": int(groundings.sum()),
        "min_gap_m": min_gap,
        "min_time_gap_s": min_time_gap,
        "rms_power_rate_w_s": math.sqrt(power_rate_sq / max(count, 1)),
    }


def actor_from_model(model: Any) -> NumpyActor:
    """The SB3 DDPG actor (``mu``: Linear-ReLU-...-Linear-Tanh) as a numpy actor."""
    linear = [m for m in model.actor.mu if hasattr(m, "weight")]
    weights = tuple(m.weight.detach().cpu().numpy().astype(np.float64) for m in linear)
    biases = tuple(m.bias.detach().cpu().numpy().astype(np.float64) for m in linear)
    space = model.action_space
    return NumpyActor(weights, biases, float(space.low[0]), float(space.high[0]))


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
    from stable_baselines3 import DDPG, TD3
    from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

    torch.set_num_threads(1)
    algo = config.algorithm
    if env is None:
        env = ShapedReward(VesselFollowingEnv(config.env), config.shaping)
    noise = OrnsteinUhlenbeckActionNoise(
        mean=np.zeros(1), sigma=np.full(1, algo.ou_sigma), theta=algo.ou_theta, dt=algo.ou_dt
    )
    extra: dict[str, Any] = {}
    if algo.name == "td3":
        extra = {
            "policy_delay": algo.policy_delay,
            "target_policy_noise": algo.target_policy_noise,
            "target_noise_clip": algo.target_noise_clip,
        }
    return (TD3 if algo.name == "td3" else DDPG)(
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
        action_noise=noise,
        policy_kwargs={"net_arch": list(algo.hidden), "activation_fn": torch.nn.ReLU},
        seed=seed,
        device="cpu",
        verbose=0,
        **extra,
    )


REPLAY_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
"""The replay buffer's arrays saved in a checkpoint's ``replay.npz``."""


def _checkpoint(model: Any, folder: Path, extra: dict[str, Any]) -> None:
    """Weights (safetensors), optimisers (weights-only torch), replay buffer and noise (npz)."""
    import torch
    from safetensors.torch import save_file

    tmp = folder.with_name(folder.name + ".tmp")
    tmp.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.policy.state_dict().items()}
    save_file(state, str(tmp / "policy_state.safetensors"))
    torch.save(
        {
            "actor": model.actor.optimizer.state_dict(),
            "critic": model.critic.optimizer.state_dict(),
        },
        tmp / "optimizers.pt",
    )
    buffer = model.replay_buffer
    np.savez(tmp / "replay.npz", **{name: getattr(buffer, name) for name in REPLAY_ARRAYS})
    meta = {
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(model._n_updates),
        "buffer_pos": int(buffer.pos),
        "buffer_full": bool(buffer.full),
        "noise_prev": model.action_noise.noise_prev.tolist(),
        **extra,
    }
    (tmp / "state.json").write_text(json.dumps(meta, indent=2))
    if folder.exists():
        import shutil

        shutil.rmtree(folder)
    os.replace(tmp, folder)


def _restore(model: Any, folder: Path) -> dict[str, Any]:
    """Load a checkpoint written by :func:`_checkpoint` into ``model`` (no pickle)."""
    import torch
    from safetensors.torch import load_file

    model.policy.load_state_dict(load_file(str(folder / "policy_state.safetensors")))
    optimizers = torch.load(folder / "optimizers.pt", weights_only=True)
    model.actor.optimizer.load_state_dict(optimizers["actor"])
    model.critic.optimizer.load_state_dict(optimizers["critic"])
    meta = json.loads((folder / "state.json").read_text())
    data = np.load(folder / "replay.npz")
    buffer = model.replay_buffer
    for name in REPLAY_ARRAYS:
        getattr(buffer, name)[...] = data[name]
    buffer.pos, buffer.full = meta["buffer_pos"], meta["buffer_full"]
    model.num_timesteps = meta["num_timesteps"]
    model._n_updates = meta["n_updates"]
    model.action_noise.noise_prev = np.asarray(meta["noise_prev"])
    return meta


PROGRESS_FIELDS = (
    "step",
    "mean_return",
    "collisions",
    "groundings",
    "min_gap_m",
    "min_time_gap_s",
    "rms_power_rate_w_s",
    "steps_per_s",
)


def _rank(result: dict[str, float], comfort_limit_w_s: float) -> tuple[float, bool, float]:
    unsafe = result["collisions"] + result["groundings"]
    return unsafe, result["rms_power_rate_w_s"] > comfort_limit_w_s, -result["mean_return"]


def better(
    candidate: dict[str, float],
    best: dict[str, float] | None,
    comfort_limit_w_s: float = math.inf,
) -> bool:
    """The safety-first rule for the best policy.

    Fewer collisions + groundings first; then an RMS power change rate within
    ``comfort_limit_w_s`` (W/s); then a higher mean return.
    """
    if best is None:
        return True
    return _rank(candidate, comfort_limit_w_s) < _rank(best, comfort_limit_w_s)


def train_run(
    config: TrainConfig,
    out: str | Path,
    seed: int = 0,
    *,
    resume: bool = False,
    progress: Callable[[int, dict[str, float] | None], None] | None = None,
) -> dict[str, Any]:
    """Train one seed into a run folder (see the module docstring for its layout).

    Parameters
    ----------
    config
        Settings.
    out
        Run folder.
    seed
        Seed of the model and the training environment.
    resume
        Continue from the newest checkpoint in ``out/checkpoints`` (error if there is none).
    progress
        Optional callback ``(step, latest evaluation or None)``.

    Returns
    -------
    dict
        ``best`` evaluation, ``final`` evaluation, ``steps``, ``wall_s``, ``steps_per_s``.
    """
    import time

    from stable_baselines3.common.callbacks import BaseCallback

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model = make_model(config, seed)
    rows: list[dict[str, float]] = []
    best: dict[str, float] | None = None
    wall_before = 0.0
    if resume:
        checkpoint = _latest_checkpoint(out)
        meta = _restore(model, checkpoint)
        rows, best, wall_before = meta.get("rows", []), meta.get("best"), meta.get("wall_s", 0.0)
    write_text_atomic(out / "config.toml", tomli_w.dumps({**to_dict(config), "seed": seed}))
    board = _tensorboard(model, out / "tensorboard")

    class _Progress(BaseCallback):
        def _on_step(self) -> bool:
            if progress is not None and self.num_timesteps % 100 == 0:
                progress(self.num_timesteps, rows[-1] if rows else None)
            return True

    run = config.run
    started = time.perf_counter()
    last = {"step": model.num_timesteps}
    while model.num_timesteps < run.total_steps:
        chunk = min(
            run.eval_every - model.num_timesteps % run.eval_every,
            run.total_steps - model.num_timesteps,
        )
        model.learn(total_timesteps=chunk, reset_num_timesteps=False, callback=_Progress())
        wall = wall_before + time.perf_counter() - started
        actor = actor_from_model(model)
        result = evaluate(actor, config.env, run.eval_episodes, run.eval_seed)
        last = {
            "step": model.num_timesteps,
            **result,
            "steps_per_s": model.num_timesteps / max(wall, 1e-9),
        }
        rows.append(last)
        _write_progress(out / "progress.csv", rows)
        if board is not None:
            for name, value in result.items():
                board.add_scalar(f"eval/{name}", value, model.num_timesteps)
            board.flush()
        if better(result, best, run.max_rms_power_rate_w_s):
            best = {**result, "step": model.num_timesteps}
            save_policy(out, actor, _policy_meta(config, seed, best))
        if (
            model.num_timesteps % run.checkpoint_every < run.eval_every
            or model.num_timesteps >= run.total_steps
        ):
            _checkpoint(
                model,
                out / "checkpoints" / f"step_{model.num_timesteps:09d}",
                {"rows": rows, "best": best, "wall_s": wall},
            )
        if progress is not None:
            progress(model.num_timesteps, last)
    wall = wall_before + time.perf_counter() - started
    if board is not None:
        board.close()
    plot_curve(rows, out / "curve.png")
    summary = {
        "seed": seed,
        "steps": int(model.num_timesteps),
        "wall_s": wall,
        "steps_per_s": model.num_timesteps / max(wall, 1e-9),
        "best": best,
        "final": last,
        "tensorboard": board is not None,
    }
    write_json_atomic(out / "summary.json", summary)
    return summary


def _tensorboard(model: Any, folder: Path) -> Any:
    """TensorBoard logs where ``tensorboard`` is installed, else ``None`` (CSV only).

    The evaluations go to ``folder/eval`` (a ``SummaryWriter``), and stable-baselines3's own
    training figures (actor and critic losses, episode returns) to ``folder/sb3``.
    """
    from stable_baselines3.common.logger import Logger, configure

    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        # an explicit logger without outputs; SB3's default makes a folder in /tmp per learn()
        model.set_logger(Logger(folder=None, output_formats=[]))
        return None
    model.set_logger(configure(str(folder / "sb3"), ["tensorboard"]))
    return SummaryWriter(str(folder / "eval"))


def _latest_checkpoint(out: Path) -> Path:
    folders = sorted(
        p
        for p in (out / "checkpoints").glob("step_*")
        if p.is_dir() and not p.name.endswith(".tmp")
    )
    if not folders:
        raise ConfigError(f"{out}: no checkpoint to resume from (looked in {out / 'checkpoints'})")
    return folders[-1]


def _policy_meta(config: TrainConfig, seed: int, best: dict[str, float]) -> dict[str, Any]:
    env = config.env
    return {
        "observation": {
            "names": [
                "speed",
                "power",
                "gap",
                "relative_speed",
                "depth_below_keel",
                "cross_section",
                "stream",
                *(["time_gap"] if env.time_gap_observation else []),
            ],
            "scales": {
                "v_scale_ms": env.v_scale_ms,
                "p_max_w": env.vessel.p_max_w,
                "g_scale_m": env.g_scale_m,
                "h_scale_m": env.h_scale_m,
                "a_scale_m2": env.a_scale_m2,
                **({"t_scale_s": env.t_scale_s} if env.time_gap_observation else {}),
            },
        },
        "reward": asdict(env.reward),
        "training": {
            "seed": seed,
            "algorithm": asdict(config.algorithm),
            "shaping": asdict(config.shaping),
            "evaluation": best,
        },
        "aisfollow_version": __version__,
    }


def _write_progress(path: Path, rows: Sequence[dict[str, float]]) -> None:
    with atomic_path(path) as tmp, tmp.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=PROGRESS_FIELDS)
        writer.writeheader()
        writer.writerows({k: row.get(k) for k in PROGRESS_FIELDS} for row in rows)


def plot_curve(rows: Sequence[dict[str, float]], path: str | Path) -> None:
    """Training curve: mean return and collisions of each evaluation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in rows]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True, dpi=110)
    ax1.plot(steps, [r["mean_return"] for r in rows], "o-")
    ax1.set_ylabel("mean return (held-back)")
    ax2.plot(steps, [r["collisions"] + r["groundings"] for r in rows], "o-", color="C3")
    ax2.set_ylabel("collisions + groundings")
    ax2.set_xlabel("training steps")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def _train_seed(args: tuple[TrainConfig, str, int, bool]) -> dict[str, Any]:
    config, out, seed, resume = args
    return train_run(config, out, seed, resume=resume)


def train(
    config: TrainConfig,
    out: str | Path,
    seeds: Sequence[int] = (0,),
    *,
    resume: bool = False,
    progress: Callable[[int, dict[str, float] | None], None] | None = None,
) -> list[dict[str, Any]]:
    """Train one run per seed; several seeds run as parallel processes up to the core count.

    One seed writes into ``out``; several write into ``out/seed_<k>`` and a ``summary.csv``
    across seeds into ``out``.
    """
    out = Path(out)
    if len(seeds) == 1:
        return [train_run(config, out, seeds[0], resume=resume, progress=progress)]
    workers = min(len(seeds), os.cpu_count() or 1)
    jobs = [(config, str(out / f"seed_{s}"), s, resume) for s in seeds]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        results = list(pool.map(_train_seed, jobs))
    with atomic_path(out / "summary.csv") as tmp, tmp.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                "seed",
                "steps",
                "wall_s",
                "steps_per_s",
                "best_step",
                "best_collisions",
                "best_groundings",
                "best_mean_return",
            ]
        )
        for r in results:
            b = r["best"] or {}
            writer.writerow(
                [
                    r["seed"],
                    r["steps"],
                    f"{r['wall_s']:.1f}",
                    f"{r['steps_per_s']:.1f}",
                    b.get("step"),
                    b.get("collisions"),
                    b.get("groundings"),
                    b.get("mean_return"),
                ]
            )
    return results
