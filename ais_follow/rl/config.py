"""Training settings: algorithm, shaping, run schedule and environment, read from TOML."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from ais_follow.budget import check_size
from ais_follow.configs import from_dict, load_config, read_toml
from ais_follow.errors import ConfigError
from ais_follow.reward.config import TimeGapLaw
from ais_follow.sim.simulator import EnvConfig

MAX_LAYERS = 8
MAX_WIDTH = 4096
"""Largest policy network: layers and units per layer."""
MAX_STEPS = 10**10
"""Most environment steps a run may ask for."""
ALGORITHMS = ("ddpg", "td3", "sac")
"""Training algorithms, as stable-baselines3 names them."""
MAX_N_STEPS = 1000
"""Longest n-step return (each sample gathers this many replay rows)."""
TRANSITION_BYTES = 512
"""Replay memory per transition, bytes (observations, actions, rewards, flags; generous)."""
EPISODE_BYTES = 500 * 20 * 8
"""Memory per evaluation episode kept for its metrics, bytes (500 steps, 20 series)."""


@dataclass(frozen=True)
class AlgorithmConfig:
    """DDPG hyperparameters (the study's Table 1 by default), or TD3's or SAC's.

    Parameters
    ----------
    name
        ``ddpg`` (the study's), ``td3`` (stable-baselines3's TD3: twin critics, delayed
        actor updates, target policy smoothing; the other settings as given here) or ``sac``
        (stable-baselines3's SAC: twin critics, a squashed Gaussian actor that explores by
        sampling, so the Ornstein-Uhlenbeck settings are unused, and an entropy bonus; the
        policy kept is the Gaussian's mean through the tanh).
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
    n_steps
        Steps of reward in the critic's target before it bootstraps: ``sum_j gamma^j r_j +
        gamma^m Q'(s_m)``, the sum ending at the episode's end or the newest transition (``m``
        steps; stable-baselines3's ``NStepReplayBuffer``). 1 is the study's one-step target.
    temporal_smoothness, spatial_smoothness
        Weights of the action-smoothness terms of the actor's loss (CAPS, Mysore et al. 2021,
        "Regularizing action policies for smooth control with reinforcement learning"; JAX
        backend only): ``temporal_smoothness * mean |pi(s_t) - pi(s_t+1)|^p +
        spatial_smoothness * mean |pi(s) - pi(s + e)|^p`` (``p``: ``smoothness_exponent``),
        ``e`` normal with standard deviation ``smoothness_noise``, actions in the actor's
        [-1, 1] scale; in units of the critic's value (the shaped return). 0: the plain actor
        loss.
    smoothness_noise
        Standard deviation of the spatial term's perturbation, in the normalised observation's
        units.
    smoothness_exponent
        ``p`` of both terms, ``mean |change|^p``: 1 is CAPS's norm (a constant pull on every
        change, however small); 2 charges a change by its square, so that a jump between zero
        and full power costs far more than the small changes of tracking a leader.
    preactivation_penalty
        Weight of ``mean z^2`` in the actor's loss, ``z`` its output before the tanh (JAX
        backend only; 0: none). A DDPG actor drifts into its tanh's saturation (``|z|`` of 10
        to 150 seen), where it passes almost no gradient: it then asks for zero or full
        power and can no longer learn its way out.
    entropy_coefficient
        SAC only: the entropy bonus's weight (alpha), in the critic's value units per nat;
        where it is learned, its start (stable-baselines3's ``ent_coef="auto_<value>"``).
    learn_entropy_coefficient
        SAC only: learn alpha so that the policy's entropy tends to ``target_entropy``
        (stable-baselines3's ``ent_coef="auto"``); ``false`` keeps it fixed.
    target_entropy
        SAC only: the entropy aimed at where alpha is learned, nats (stable-baselines3's
        ``"auto"`` is minus the action's dimension, -1).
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
    n_steps: int = 1
    temporal_smoothness: float = 0.0
    spatial_smoothness: float = 0.0
    smoothness_noise: float = 0.05
    smoothness_exponent: float = 1.0
    preactivation_penalty: float = 0.0
    entropy_coefficient: float = 1.0
    learn_entropy_coefficient: bool = True
    target_entropy: float = -1.0

    def __post_init__(self) -> None:
        self._check_smoothness()
        if not 1 <= self.n_steps <= MAX_N_STEPS:
            raise ConfigError(f"n_steps must be in [1, {MAX_N_STEPS}], got {self.n_steps}")
        if self.name not in ALGORITHMS:
            raise ConfigError(
                f"algorithm name must be one of {list(ALGORITHMS)}, got {self.name!r}"
            )
        self._check_entropy()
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
        if self.learning_starts < 0:
            raise ConfigError(f"learning_starts must be >= 0, got {self.learning_starts}")
        if len(self.hidden) > MAX_LAYERS or max(self.hidden) > MAX_WIDTH:
            raise ConfigError(
                f"hidden must have at most {MAX_LAYERS} layers of at most {MAX_WIDTH} units, "
                f"got {list(self.hidden)}"
            )
        check_size("buffer_size", self.buffer_size, self.buffer_size * TRANSITION_BYTES)
        check_size("batch_size", self.batch_size, self.batch_size * max(self.hidden) * 64)

    def _check_entropy(self) -> None:
        if not (math.isfinite(self.entropy_coefficient) and self.entropy_coefficient > 0):
            raise ConfigError(
                f"entropy_coefficient must be finite and > 0, got {self.entropy_coefficient}"
            )
        if not math.isfinite(self.target_entropy):
            raise ConfigError(f"target_entropy must be finite, got {self.target_entropy}")

    def _check_smoothness(self) -> None:
        for name in ("temporal_smoothness", "spatial_smoothness", "preactivation_penalty"):
            weight = getattr(self, name)
            if not (math.isfinite(weight) and weight >= 0):
                raise ConfigError(f"{name} must be finite and >= 0, got {weight}")
        if not (math.isfinite(self.smoothness_noise) and self.smoothness_noise > 0):
            raise ConfigError(f"smoothness_noise must be positive, got {self.smoothness_noise}")
        if self.smoothness_exponent not in (1.0, 2.0):
            raise ConfigError(f"smoothness_exponent must be 1 or 2, got {self.smoothness_exponent}")

    @property
    def extends_actor_loss(self) -> bool:
        """Whether the actor's loss has a smoothness or pre-activation term (JAX only)."""
        return (
            self.temporal_smoothness > 0
            or self.spatial_smoothness > 0
            or self.preactivation_penalty > 0
        )


@dataclass(frozen=True)
class ShapingConfig:
    """Reward shaping on top of the study's reward (identity by default).

    Parameters
    ----------
    reward_scale
        The reward the agent learns from is multiplied by this.
    collision_penalty
        Subtracted (after scaling) on collision or grounding.
    coast_gap_margin_m
        Margin of the coast-gap term, m (0: off): the gap that would be left if the follower
        cut its power now and coasted (:func:`ais_follow.sim.observation.coast_gap_m`)
        should stay above it.
    coast_gap_penalty
        Subtracted (after scaling) per step in proportion to how far the coast gap falls
        below the margin: ``coast_gap_penalty * clip((margin - coast gap) / margin, 0, 1)``
        (full at a coast gap of zero and below; an uncapped version trained worse, see
        docs/train.md).
    coast_gap_closing_share
        The margin grows by this share of the distance ``D`` the follower would close while
        coasting: ``margin = coast_gap_margin_m + share * D`` (0: a fixed margin). With a
        share, steady following (``D = 0``) is free down to ``coast_gap_margin_m`` while an
        approach is asked for more room, as the IDM's desired gap grows with the approach
        rate.
    power_rate_limit_w_s
        Limit of the power-rate term, W/s (0: off): a step whose engine power changes faster
        than this is penalised, on top of the study's quadratic comfort term (issue 17's
        "smaller beta with a maximum-rate term").
    power_rate_penalty
        Subtracted (after scaling) per step in proportion to how far the power rate exceeds
        the limit: ``power_rate_penalty * clip((|dP/dt| - limit) / limit, 0, 1)`` (full at
        twice the limit and above).
    """

    reward_scale: float = 1.0
    collision_penalty: float = 0.0
    coast_gap_margin_m: float = 0.0
    coast_gap_penalty: float = 0.0
    coast_gap_closing_share: float = 0.0
    power_rate_limit_w_s: float = 0.0
    power_rate_penalty: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "reward_scale",
            "collision_penalty",
            "coast_gap_margin_m",
            "coast_gap_penalty",
            "coast_gap_closing_share",
            "power_rate_limit_w_s",
            "power_rate_penalty",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"shaping {name} must be finite and non-negative, got {value}")
        if not self.reward_scale > 0:
            raise ConfigError(f"shaping reward_scale must be positive, got {self.reward_scale}")
        if (self.coast_gap_penalty > 0) != (self.coast_gap_margin_m > 0):
            raise ConfigError(
                "shaping coast_gap_penalty and coast_gap_margin_m must be set together"
            )
        if self.coast_gap_closing_share > 0 and self.coast_gap_penalty == 0:
            raise ConfigError("shaping coast_gap_closing_share needs the coast-gap penalty on")
        if (self.power_rate_penalty > 0) != (self.power_rate_limit_w_s > 0):
            raise ConfigError(
                "shaping power_rate_penalty and power_rate_limit_w_s must be set together"
            )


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
        if self.total_steps > MAX_STEPS:
            raise ConfigError(
                f"total_steps must be at most {MAX_STEPS:.0e}, got {self.total_steps}"
            )
        check_size("eval_episodes", self.eval_episodes, self.eval_episodes * EPISODE_BYTES)
        if not self.max_rms_power_rate_w_s > 0:
            raise ConfigError("max_rms_power_rate_w_s must be positive")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs."""

    algorithm: AlgorithmConfig = field(default_factory=AlgorithmConfig)
    shaping: ShapingConfig = field(default_factory=ShapingConfig)
    run: RunConfig = field(default_factory=RunConfig)
    env: EnvConfig = field(default_factory=EnvConfig)


RUN_ONLY_KEYS = ("seed", "reward_sources", "backend")
"""Top-level keys of a run's ``config.toml`` that are records, not settings."""


def load_train_config(path: str | Path | None = None, law: TimeGapLaw | None = None) -> TrainConfig:
    """Read a training config (``[algorithm]``, ``[shaping]``, ``[run]``, ``[env]`` tables).

    Parameters
    ----------
    path
        TOML file; ``None``: the study's settings.
    law
        A calibrated time-gap law (``reward.toml`` from ``fit-reward``). It replaces only
        ``mu``, ``sigma`` and ``t_max_s`` of ``[env.reward]``; ``beta`` stays the config's.
    """
    config = load_config(TrainConfig, path)
    if law is not None:
        config = replace(config, env=replace(config.env, reward=law.apply(config.env.reward)))
    return config


def reward_sources(path: str | Path | None, law: TimeGapLaw | None) -> dict[str, str]:
    """Where each reward field of :func:`load_train_config` came from, for ``config.toml``.

    Returns
    -------
    dict
        Field name to ``reward.toml`` path, training config path, or ``default``.
    """
    given: set[str] = set()
    if path is not None:
        given = set(read_toml(path).get("env", {}).get("reward", {}))
    sources = {}
    for name in ("mu", "sigma", "t_max_s", "beta"):
        if law is not None and name != "beta":
            sources[name] = str(law.source)
        elif name in given:
            sources[name] = str(path)
        else:
            sources[name] = "default"
    return sources


def load_run_config(folder: str | Path) -> TrainConfig | None:
    """The settings a run (or shipped model) folder was trained with, from its ``config.toml``.

    Returns ``None`` when the folder has no ``config.toml``.
    """
    path = Path(folder) / "config.toml"
    if not path.exists():
        return None
    raw = read_toml(path)
    for key in RUN_ONLY_KEYS:
        raw.pop(key, None)
    return from_dict(TrainConfig, raw, str(path))


def load_run_env(folder: str | Path) -> EnvConfig | None:
    """The environment a run folder was trained on (``None`` without ``config.toml``)."""
    config = load_run_config(folder)
    return None if config is None else config.env
