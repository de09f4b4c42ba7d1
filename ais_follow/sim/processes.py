"""AR(1) processes for the leader and the river, as in the study's training environment.

``X_{t+1} = c + phi X_t + u_t`` with ``u_t ~ N(0, sigma^2)``, one independent process per
quantity and episode (Table 2 of the study). The leader's speed through the water is kept at
least 2 m/s and the depth below keel at least 0, inside the process. Initial values come from
each process's stationary distribution ``N(c / (1 - phi), sigma^2 / (1 - phi^2))``, clipped
likewise; the leader's initial speed is drawn uniformly instead (the study's initialisation).
Everything is vectorised over a batch of episodes.

The functions are pure: the random numbers come in as arrays of standard normal draws (from a
numpy ``Generator`` or ``jax.random``), and they compute in the namespace of their inputs
(:func:`ais_follow.arrays.namespace`), so numpy and jitted JAX runs share them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ais_follow.arrays import namespace
from ais_follow.errors import ConfigError


@dataclass(frozen=True)
class AR1:
    """One AR(1) process ``X_{t+1} = c + phi X_t + u``, ``u ~ N(0, variance)``.

    Parameters
    ----------
    c
        Constant, in the unit of the quantity.
    phi
        Autoregressive coefficient, ``|phi| < 1``.
    variance
        Innovation variance, in the unit squared.
    """

    c: float
    phi: float
    variance: float

    def __post_init__(self) -> None:
        if not abs(self.phi) < 1:
            raise ConfigError(
                f"AR(1) phi must be in (-1, 1) for a stationary process, got {self.phi}"
            )
        if not self.variance >= 0:
            raise ConfigError(f"AR(1) variance must be non-negative, got {self.variance}")

    @property
    def mean(self) -> float:
        """Stationary mean ``c / (1 - phi)``."""
        return self.c / (1.0 - self.phi)

    @property
    def std(self) -> float:
        """Stationary standard deviation ``sqrt(variance / (1 - phi^2))``."""
        return math.sqrt(self.variance / (1.0 - self.phi**2))

    def stationary(self, normal: np.ndarray) -> np.ndarray:
        """Values of the stationary distribution from standard normal draws ``normal``."""
        return self.mean + self.std * normal

    def step(self, x: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """One step of the process for a batch, with standard normal innovations ``normal``."""
        return self.c + self.phi * x + math.sqrt(self.variance) * normal


@dataclass(frozen=True)
class ProcessConfig:
    """The study's AR(1) parameters (Table 2) and bounds.

    Parameters
    ----------
    leader_speed
        Leader speed over ground, m/s (c 0.010, phi 0.994, variance 0.034).
    depth_below_keel
        Depth below keel, m (c 0.262, phi 0.951, variance 0.381).
    cross_section
        River cross-section, m^2 (c 4.992, phi 0.997, variance 598).
    stream
        Stream along the direction of travel, m/s (c 0, phi 0.993, variance 0.030).
    min_leader_speed_through_water_ms
        The leader's speed relative to the stream is kept at least this, m/s.
    min_depth_below_keel_m
        Depth below keel is kept at least this, m.
    min_cross_section_m2
        Cross-section is kept at least this, m^2 (not in the study; a guard, far below the
        process's range).
    leader_power_share
        ``None`` (the study): the leader's speed is the AR(1) ``leader_speed``. Else the
        leader is a vessel like the follower whose engine power share ``P / P_max`` is this
        AR(1) process (clipped to ``leader_power_share_range``), and its speed follows from
        the dynamics in the same river (not in the study: a leader that accelerates as a
        vessel does, like the leaders of validation). The ``leader_speed`` process is then
        not used; its innovations drive the power share.
    leader_power_share_range
        Lowest and highest power share of a powered leader.
    powered_leader_share
        Share of episodes whose leader is powered when ``leader_power_share`` is set; the
        others have the study's AR(1) leader speed (a training mix of both leaders). Each
        episode's kind is drawn at reset, from the same uniform number as its leader's
        initial speed (split so that kind and speed stay independent and uniform), so the
        random numbers drawn stay the same.
    """

    leader_speed: AR1 = field(default_factory=lambda: AR1(0.010, 0.994, 0.034))
    depth_below_keel: AR1 = field(default_factory=lambda: AR1(0.262, 0.951, 0.381))
    cross_section: AR1 = field(default_factory=lambda: AR1(4.992, 0.997, 598.0))
    stream: AR1 = field(default_factory=lambda: AR1(0.0, 0.993, 0.030))
    min_leader_speed_through_water_ms: float = 2.0
    min_depth_below_keel_m: float = 0.0
    min_cross_section_m2: float = 200.0
    leader_power_share: AR1 | None = None
    leader_power_share_range: tuple[float, float] = (0.05, 1.0)
    powered_leader_share: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.powered_leader_share <= 1.0:
            raise ConfigError(
                f"powered_leader_share must be in (0, 1], got {self.powered_leader_share}"
            )
        if self.powered_leader_share < 1.0 and self.leader_power_share is None:
            raise ConfigError(
                "powered_leader_share below 1 needs [env.processes.leader_power_share] "
                "(the powered leader's process)"
            )
        low, high = self.leader_power_share_range
        if not 0.0 <= low <= high <= 1.0:
            raise ConfigError(
                "leader_power_share_range must be an ordered pair in [0, 1], got "
                f"{self.leader_power_share_range}"
            )

    @property
    def mixes_leaders(self) -> bool:
        """Whether episodes draw their leader's kind (powered or the study's AR(1) speed)."""
        return self.leader_power_share is not None and self.powered_leader_share < 1.0


class ProcessState(NamedTuple):
    """Current values of the processes for a batch (arrays of one length; a JAX pytree).

    Parameters
    ----------
    leader_speed_ms
        Leader speed over ground, m/s.
    depth_below_keel_m
        Depth below keel, m.
    cross_section_m2
        Wetted cross-section, m^2.
    stream_ms
        Stream along the direction of travel, m/s.
    """

    leader_speed_ms: np.ndarray
    depth_below_keel_m: np.ndarray
    cross_section_m2: np.ndarray
    stream_ms: np.ndarray


ADVANCE_DRAWS = 4
"""Standard normal draws per episode and step, in order: leader, depth, cross-section, stream."""


def bounded(config: ProcessConfig, state: ProcessState) -> ProcessState:
    """The state with the bounds of ``config`` applied (a new state)."""
    xp = namespace(*state)
    return ProcessState(
        leader_speed_ms=xp.maximum(
            state.leader_speed_ms, state.stream_ms + config.min_leader_speed_through_water_ms
        ),
        depth_below_keel_m=xp.maximum(state.depth_below_keel_m, config.min_depth_below_keel_m),
        cross_section_m2=xp.maximum(state.cross_section_m2, config.min_cross_section_m2),
        stream_ms=state.stream_ms,
    )


def initial_state(
    config: ProcessConfig, normals: np.ndarray, leader_speed_ms: np.ndarray | None = None
) -> ProcessState:
    """Initial values: river processes stationary; leader speed as given (then bounded).

    Parameters
    ----------
    config
        The processes.
    normals
        Standard normal draws ``(3, n)`` for depth, cross-section and stream, and a fourth
        row for the leader speed where ``leader_speed_ms`` is not given.
    leader_speed_ms
        Initial leader speeds over ground, m/s; default from the stationary distribution.
    """
    leader = (
        leader_speed_ms
        if leader_speed_ms is not None
        else config.leader_speed.stationary(normals[3])
    )
    river = ProcessState(
        leader_speed_ms=leader,
        depth_below_keel_m=config.depth_below_keel.stationary(normals[0]),
        cross_section_m2=config.cross_section.stationary(normals[1]),
        stream_ms=config.stream.stationary(normals[2]),
    )
    return bounded(config, river)


def advance(config: ProcessConfig, state: ProcessState, normals: np.ndarray) -> ProcessState:
    """One step of every process, then the bounds.

    Parameters
    ----------
    config
        The processes.
    state
        Values now.
    normals
        Standard normal innovations ``(ADVANCE_DRAWS, n)``: leader, depth, cross-section,
        stream.
    """
    return bounded(
        config,
        ProcessState(
            config.leader_speed.step(state.leader_speed_ms, normals[0]),
            config.depth_below_keel.step(state.depth_below_keel_m, normals[1]),
            config.cross_section.step(state.cross_section_m2, normals[2]),
            config.stream.step(state.stream_ms, normals[3]),
        ),
    )
