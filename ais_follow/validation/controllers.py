"""Follower controllers: the trained RL policy and an Intelligent Driver Model baseline.

A controller maps the physical state of a batch of followers to engine power (W). Both see the
same state; the RL policy gets it through the training environment's observation scaling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ais_follow.errors import ConfigError
from ais_follow.reward.function import STUDY_MU, STUDY_SIGMA
from ais_follow.rl.policy import NumpyActor
from ais_follow.sim import dynamics
from ais_follow.sim.observation import FollowerState

__all__ = ["Controller", "FollowerState", "IDMController", "IDMParams", "RLController"]


class Controller(Protocol):
    """Anything that turns follower states into engine power (W)."""

    name: str

    def __call__(self, state: FollowerState) -> np.ndarray:
        """Engine power for each follower, W."""
        ...


@dataclass
class RLController:
    """A trained actor (``ais_follow.rl.policy``) driving through its own observations.

    The observation spec comes with the actor (``policy.json``), so a policy folder alone
    decides what the controller computes; the engine power is the action times the
    ``P_max`` the policy was trained with.
    """

    actor: NumpyActor
    name: str = "rl"

    def __post_init__(self) -> None:
        if self.actor.observation is None:
            raise ConfigError("the RL controller needs an actor with its observation spec")

    def __call__(self, state: FollowerState) -> np.ndarray:
        """Engine power for each follower, W."""
        spec = self.actor.observation
        assert spec is not None
        return np.clip(self.actor(spec.build(state)), 0.0, 1.0) * spec.p_max_w


@dataclass(frozen=True)
class IDMParams:
    """Intelligent Driver Model parameters for an inland vessel.

    Parameters
    ----------
    desired_speed_ms
        Desired speed through the water ``v0``, m/s (a loaded 110 m vessel cruises at 4 to
        4.5 m/s through the water).
    time_gap_s
        Desired bow-to-stern time gap ``T`` on the speed through the water, s; by default the
        mode of the study's lognormal, ``exp(5.41 - 1.06^2)`` = 72.6 s.
    min_gap_m
        Standstill gap ``s0``, m.
    max_accel_ms2
        Maximum acceleration ``a``, m/s^2 (full power from 2 m/s gives about 0.02).
    comfortable_decel_ms2
        Comfortable deceleration ``b``, m/s^2 (coasting at 5 m/s gives about 0.02).
    exponent
        Free-road exponent ``delta``.
    """

    desired_speed_ms: float = 4.5
    time_gap_s: float = math.exp(STUDY_MU - STUDY_SIGMA**2)
    min_gap_m: float = 50.0
    max_accel_ms2: float = 0.02
    comfortable_decel_ms2: float = 0.02
    exponent: float = 4.0


def idm_acceleration(params: IDMParams, state: FollowerState) -> np.ndarray:
    """IDM desired acceleration, m/s^2.

    ``a [1 - (v_tw / v0)^delta - (s* / s)^2]`` with
    ``s* = s0 + v_tw T + v dv / (2 sqrt(a b))``, ``dv = v - v_leader`` (approach rate, over
    ground) and ``v_tw`` the speed through the water.
    """
    v = np.asarray(state.speed_ms, float)
    v_tw = np.maximum(v - state.stream_ms, 0.0)
    approach = v - state.leader_speed_ms
    wanted = params.min_gap_m + v_tw * params.time_gap_s
    wanted = wanted + v * approach / (
        2.0 * math.sqrt(params.max_accel_ms2 * params.comfortable_decel_ms2)
    )
    gap = np.maximum(np.asarray(state.gap_m, float), 1.0)
    free = 1.0 - (v_tw / params.desired_speed_ms) ** params.exponent
    return params.max_accel_ms2 * (free - (np.maximum(wanted, 0.0) / gap) ** 2)


@dataclass
class IDMController:
    """IDM in the power domain: desired acceleration, then inverse dynamics to engine power.

    The power is the one whose thrust gives ``m_eff a_IDM`` plus the resistance at the
    current speed (:func:`ais_follow.sim.dynamics.power_for_acceleration`), clipped to
    ``[0, P_max]``.
    """

    vessel: dynamics.VesselParams
    params: IDMParams
    name: str = "idm"

    def __call__(self, state: FollowerState) -> np.ndarray:
        """Engine power for each follower, W."""
        river = dynamics.RiverGeometry(
            state.depth_below_keel_m, state.cross_section_m2, state.stream_ms
        )
        accel = idm_acceleration(self.params, state)
        return dynamics.power_for_acceleration(self.vessel, accel, state.speed_ms, river)
