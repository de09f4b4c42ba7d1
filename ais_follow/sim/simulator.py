"""A batch of vessel-following episodes: follower dynamics, AR(1) leader and river, reward.

This is the one implementation of the training environment's physics and bookkeeping; the
gymnasium environment (:mod:`ais_follow.sim.env`) is a single-episode view of it, and scenario
runs use it with many followers at once. Everything is numpy over the batch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ais_follow.errors import ConfigError
from ais_follow.reward.function import RewardConfig
from ais_follow.sim import dynamics
from ais_follow.sim.observation import FollowerState, ObservationSpec
from ais_follow.sim.processes import ProcessConfig, ProcessState, advance, initial_state


@dataclass(frozen=True)
class EnvConfig:
    """Settings of the training environment (the study's by default).

    Parameters
    ----------
    vessel
        The follower (the study's 110 m vessel).
    processes
        AR(1) leader and river processes.
    reward
        Reward parameters: the time-gap law (default the study's mu 5.41, sigma 1.06; a
        ``reward.toml`` replaces it) and the comfort weight beta (default the study's 0.0004).
    dt_s
        Step, s.
    episode_steps
        Steps per episode before truncation.
    initial_gap_m
        Bow-to-stern gap at the start, m.
    initial_speed_ms
        Range of the initial follower and leader speeds over ground, m/s.
    max_initial_limit_share
        The follower's initial speed through the water is kept below this share of its limit
        speed.
    terminate_on_grounding
        End the episode on grounding (depth below keel minus squat below 0). Note that the
        study's depth process is clipped at 0, and about a third of its 500-step episodes
        touch 0, where any moving vessel grounds; ``info["grounding"]`` is reported either way.
    v_scale_ms, g_scale_m, h_scale_m, a_scale_m2
        Observation scales: speed (m/s), gap (m), depth below keel (m), cross-section (m^2).
    time_gap_observation
        Append an eighth observation, the time gap over ``t_scale_s`` (not in the study;
        clipped to [0, 5], and 5 where the speed through the water is not positive).
    t_scale_s
        Scale of the time-gap observation, s.
    """

    vessel: dynamics.VesselParams = field(default_factory=dynamics.VesselParams)
    processes: ProcessConfig = field(default_factory=ProcessConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    dt_s: float = 1.0
    episode_steps: int = 500
    initial_gap_m: float = 600.0
    initial_speed_ms: tuple[float, float] = (2.0, 6.0)
    max_initial_limit_share: float = 0.9
    terminate_on_grounding: bool = True
    v_scale_ms: float = 6.0
    g_scale_m: float = 800.0
    h_scale_m: float = 3.0
    a_scale_m2: float = 1500.0
    time_gap_observation: bool = False
    t_scale_s: float = 300.0

    def __post_init__(self) -> None:
        if not self.dt_s > 0 or self.episode_steps < 1:
            raise ConfigError("dt_s must be positive and episode_steps at least 1")
        if not self.initial_gap_m > 0:
            raise ConfigError(f"initial_gap_m must be positive, got {self.initial_gap_m}")
        low, high = self.initial_speed_ms
        if not 0 <= low <= high:
            raise ConfigError(
                f"initial_speed_ms must be an ordered pair >= 0, got {self.initial_speed_ms}"
            )
        for name in ("v_scale_ms", "g_scale_m", "h_scale_m", "a_scale_m2", "t_scale_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be positive")


@dataclass(frozen=True)
class SafetyState:
    """The one collision and grounding state of a step (arrays of one length).

    Parameters
    ----------
    collision
        The bow-to-stern gap is 0 m or less.
    grounding
        The depth below keel minus the squat is below 0 m.
    squat_m
        Squat at the speed through the water, m.
    """

    collision: np.ndarray
    grounding: np.ndarray
    squat_m: np.ndarray


def safety_state(
    vessel: dynamics.VesselParams,
    gap_m: np.ndarray,
    depth_below_keel_m: np.ndarray,
    speed_through_water_ms: np.ndarray,
    cross_section_m2: np.ndarray,
) -> SafetyState:
    """Collision and grounding: computed here only; the env, scenarios and metrics read it.

    Parameters
    ----------
    vessel
        The follower.
    gap_m
        Bow-to-stern gap to the vessel ahead, m (NaN for none: no collision).
    depth_below_keel_m
        Depth below keel at rest, m.
    speed_through_water_ms
        Speed through the water, m/s.
    cross_section_m2
        Wetted cross-section of the river, m^2.
    """
    depth = dynamics.water_depth(vessel, depth_below_keel_m)
    squat = dynamics.squat(vessel, speed_through_water_ms, cross_section_m2, depth)
    gap = np.asarray(gap_m, float)
    return SafetyState(
        collision=gap <= 0,
        grounding=np.asarray(depth_below_keel_m, float) - squat < 0,
        squat_m=squat,
    )


def observation_size(config: EnvConfig) -> int:
    """Number of observations: the study's 7, plus the time gap where configured."""
    return ObservationSpec.from_env(config).size


def observation(config: EnvConfig, state: FollowerState) -> np.ndarray:
    """The normalised observations ``(n, observation_size)`` of ``config``, float32.

    See :meth:`ais_follow.sim.observation.ObservationSpec.build`.
    """
    return ObservationSpec.from_env(config).build(state)


@dataclass
class BatchState:
    """State of a batch of episodes (arrays of one length)."""

    speed_ms: np.ndarray
    power_w: np.ndarray
    gap_m: np.ndarray
    follower_position_m: np.ndarray
    leader_position_m: np.ndarray
    river: ProcessState
    steps: np.ndarray
    done: np.ndarray


class FollowingSimulator:
    """``n`` independent vessel-following episodes in the AR(1) training world.

    Parameters
    ----------
    config
        Environment settings.
    n
        Batch size.
    """

    def __init__(self, config: EnvConfig | None = None, n: int = 1) -> None:
        self.config = config or EnvConfig()
        self.n = n
        self.spec = ObservationSpec.from_env(self.config)
        self.state: BatchState | None = None

    def _river(self, state: BatchState) -> dynamics.RiverGeometry:
        return dynamics.RiverGeometry(
            state.river.depth_below_keel_m, state.river.cross_section_m2, state.river.stream_ms
        )

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """Start every episode; return the observations ``(n, spec.size)``."""
        cfg = self.config
        low, high = cfg.initial_speed_ms
        leader = rng.uniform(low, high, self.n)
        river = initial_state(cfg.processes, rng, self.n, leader_speed_ms=leader)
        follower = rng.uniform(low, high, self.n)
        depth = dynamics.water_depth(cfg.vessel, river.depth_below_keel_m)
        v_lim = dynamics.limit_speed(cfg.vessel, river.cross_section_m2, depth)
        follower = np.minimum(follower, cfg.max_initial_limit_share * v_lim + river.stream_ms)
        self.state = BatchState(
            speed_ms=follower,
            power_w=np.zeros(self.n),
            gap_m=np.full(self.n, cfg.initial_gap_m),
            follower_position_m=np.zeros(self.n),
            leader_position_m=np.full(self.n, cfg.initial_gap_m),
            river=river,
            steps=np.zeros(self.n, dtype=np.int64),
            done=np.zeros(self.n, dtype=bool),
        )
        return self.observe()

    def follower_state(self) -> FollowerState:
        """What each follower senses now."""
        s = self.state
        assert s is not None, "call reset() first"
        river = s.river
        return FollowerState(
            s.speed_ms,
            s.power_w,
            s.gap_m,
            river.leader_speed_ms,
            river.depth_below_keel_m,
            river.cross_section_m2,
            river.stream_ms,
        )

    def observe(self) -> np.ndarray:
        """The normalised observations, float32 ``(n, spec.size)``."""
        return self.spec.build(self.follower_state())

    def step(
        self, action: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Advance every episode one step with actions in [0, 1] (engine power share).

        Returns
        -------
        observation : numpy.ndarray
            ``(n, spec.size)`` after the step.
        info : dict
            Arrays: ``reward``, ``safety``, ``comfort``, ``time_gap_s``, ``gap_m``,
            ``speed_ms``, ``speed_through_water_ms``, ``leader_speed_ms``, ``power_w``,
            ``acceleration_ms2``, ``depth_below_keel_m``, ``cross_section_m2``, ``stream_ms``,
            ``squat_m``, ``collision``, ``grounding``, ``terminated``, ``truncated``.
        """
        cfg, s = self.config, self.state
        assert s is not None, "call reset() first"
        a = np.clip(np.asarray(action, float).reshape(self.n), 0.0, 1.0)
        power = a * cfg.vessel.p_max_w
        power_rate = (power - s.power_w) / cfg.dt_s
        river = self._river(s)
        speed, position, accel = dynamics.step(
            cfg.vessel, power, s.speed_ms, s.follower_position_m, river, cfg.dt_s
        )
        old_leader = s.river.leader_speed_ms
        s.river = advance(cfg.processes, s.river, rng)
        leader_position = (
            s.leader_position_m + (old_leader + s.river.leader_speed_ms) * cfg.dt_s / 2
        )
        s.gap_m = (
            s.gap_m + (leader_position - s.leader_position_m) - (position - s.follower_position_m)
        )
        s.speed_ms, s.follower_position_m, s.leader_position_m, s.power_w = (
            speed,
            position,
            leader_position,
            power,
        )
        s.steps += 1
        through_water = s.speed_ms - s.river.stream_ms
        terms = cfg.reward.terms(s.gap_m, through_water, power_rate, cfg.dt_s, cfg.vessel.p_max_w)
        new_river = self._river(s)
        safety = safety_state(
            cfg.vessel, s.gap_m, new_river.depth_below_keel_m, through_water, new_river.area_m2
        )
        collision, grounding, squat = safety.collision, safety.grounding, safety.squat_m
        terminated = collision | (grounding & cfg.terminate_on_grounding)
        truncated = ~terminated & (s.steps >= cfg.episode_steps)
        s.done = terminated | truncated
        info = {
            **terms,
            "gap_m": s.gap_m.copy(),
            "speed_ms": s.speed_ms.copy(),
            "speed_through_water_ms": through_water,
            "leader_speed_ms": s.river.leader_speed_ms.copy(),
            "power_w": power,
            "acceleration_ms2": accel,
            "depth_below_keel_m": s.river.depth_below_keel_m.copy(),
            "cross_section_m2": s.river.cross_section_m2.copy(),
            "stream_ms": s.river.stream_ms.copy(),
            "squat_m": squat,
            "collision": collision,
            "grounding": grounding,
            "terminated": terminated,
            "truncated": truncated,
        }
        return self.observe(), info
