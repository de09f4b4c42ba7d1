"""Follower controllers: the trained RL policy and an Intelligent Driver Model baseline.

A controller maps the physical state of a batch of followers to engine power (W). Both see the
same state; the RL policy gets it through the training environment's observation scaling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from ais_follow.errors import ConfigError
from ais_follow.reward.function import STUDY_MU, STUDY_SIGMA
from ais_follow.rl.policy import NumpyActor
from ais_follow.sim import dynamics
from ais_follow.sim.observation import FollowerState
from ais_follow.sim.simulator import (
    check_rate_limits,
    filtered_leader_accel_ms2,
    rate_limited_power_w,
)
from ais_follow.validation.config import SafetyFilterParams

__all__ = [
    "Controller",
    "FollowerState",
    "GuardTrace",
    "IDMController",
    "IDMParams",
    "RLController",
    "SafetyFilter",
    "SafetyFilterParams",
    "bounded_idm",
    "guard_alone",
    "guard_trace",
    "idm_params",
]


class Controller(Protocol):
    """Anything that turns follower states into engine power (W)."""

    name: str

    def __call__(self, state: FollowerState) -> np.ndarray:
        """Engine power for each follower, W."""
        ...


@dataclass(frozen=True)
class GuardTrace:
    """What a guarded controller's last call asked for and what its guard allowed.

    Parameters
    ----------
    asked_power_w
        The power the controller's law asked for, before its guard and rate bound, W.
    guard_cap_w
        The most power its guard allowed, W (``inf`` without a guard).
    """

    asked_power_w: np.ndarray
    guard_cap_w: np.ndarray


def guard_trace(controller: Controller | None) -> GuardTrace | None:
    """The last call's :class:`GuardTrace` of ``controller``; ``None`` if it keeps none.

    The RL controller keeps one (its actor's action and its coast guard's cap); the IDM does
    not; a safety filter passes on its controller's.
    """
    return getattr(controller, "last_guard_trace", None)


@dataclass
class RLController:
    """A trained actor (``ais_follow.rl.policy``) driving through its own observations.

    The observation spec comes with the actor (``policy.json``), so a policy folder alone
    decides what the controller computes; the engine power is the action times the
    ``P_max`` the policy was trained with, under the policy's coast guard and within its
    power-rate bound (:meth:`ais_follow.rl.policy.NumpyActor.guard_cap_w`, then
    :meth:`~ais_follow.rl.policy.NumpyActor.bounded_power_w`; neither for most
    policies). A guard that reads the leader's slowing from a filtered acceleration has its
    filter here, as it had in training (:func:`ais_follow.sim.simulator.filtered_leader_accel_ms2`
    over the one-step accelerations the followers sense, 0 at a run's start).
    """

    actor: NumpyActor
    name: str = "rl"
    last_guard_trace: GuardTrace | None = field(default=None, init=False, repr=False)
    _filtered_ms2: np.ndarray | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.actor.observation is None:
            raise ConfigError("the RL controller needs an actor with its observation spec")

    def reset(self) -> None:
        """Forget the filtered leader accelerations and the last trace (a new run starts)."""
        self._filtered_ms2 = None
        self.last_guard_trace = None

    def _with_filtered_accel(self, state: FollowerState) -> FollowerState:
        """``state`` with the guard's filtered leader acceleration, the filter advanced."""
        guard = self.actor.coast_guard
        if guard is None or not guard.filters_leader:
            return state
        if state.leader_accel_ms2 is None:
            raise ConfigError("this policy's coast guard needs the leaders' accelerations sensed")
        accel = np.asarray(state.leader_accel_ms2, float)
        before = self._filtered_ms2
        if before is None or before.shape != accel.shape:
            before = np.zeros_like(accel)
        dt = self.actor.control_dt_s
        self._filtered_ms2 = filtered_leader_accel_ms2(
            before, accel, dt, guard.leader_decel_filter_s
        )
        return replace(state, leader_accel_filtered_ms2=self._filtered_ms2)

    def asked_power_w(self, state: FollowerState) -> np.ndarray:
        """The power the actor's action asks for, W (before the guard and the rate bound).

        A subclass that puts another law in the actor's place overrides this alone.
        """
        spec = self.actor.observation
        assert spec is not None
        return np.clip(self.actor(spec.build(state)), 0.0, 1.0) * spec.p_max_w

    def __call__(self, state: FollowerState) -> np.ndarray:
        """Engine power for each follower, W (the call's :class:`GuardTrace` kept)."""
        state = self._with_filtered_accel(state)
        asked = np.asarray(self.asked_power_w(state), float)
        cap = self.actor.guard_cap_w(state)
        self.last_guard_trace = GuardTrace(asked, cap)
        return self.actor.bounded_power_w(np.minimum(asked, cap), state.power_w)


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

    Parameters
    ----------
    vessel
        The follower.
    params
        The IDM's law.
    name
        The controller's name in reports.
    power_rate_limit_w_s
        Largest change (with ``power_cut_rate_limit_w_s``, increase) of the power, W/s
        (0: none): the power moves from the follower's present power towards the IDM's
        no faster (:func:`bounded_idm`).
    power_cut_rate_limit_w_s
        Largest decrease, W/s (0: ``power_rate_limit_w_s``).
    dt_s
        Time between two calls, s (the bound's step).
    """

    vessel: dynamics.VesselParams
    params: IDMParams
    name: str = "idm"
    power_rate_limit_w_s: float = 0.0
    power_cut_rate_limit_w_s: float = 0.0
    dt_s: float = 1.0

    def __post_init__(self) -> None:
        check_rate_limits(self.power_rate_limit_w_s, self.power_cut_rate_limit_w_s)
        if not self.dt_s > 0:
            raise ConfigError(f"the IDM's dt_s must be positive, got {self.dt_s}")

    def __call__(self, state: FollowerState) -> np.ndarray:
        """Engine power for each follower, W."""
        accel = idm_acceleration(self.params, state)
        asked = dynamics.power_for_acceleration(self.vessel, accel, state.speed_ms, state.river)
        return rate_limited_power_w(
            asked,
            np.asarray(state.power_w, float),
            self.power_rate_limit_w_s,
            self.dt_s,
            self.power_cut_rate_limit_w_s,
        )


GUARD_ALONE_BIAS = 20.0
"""The constant actor's pre-activation in :func:`guard_alone`: ``tanh(20)`` is 1 in float64."""


def guard_alone(actor: NumpyActor) -> RLController:
    """A policy's coast guard and rate bound behind an actor that asks for full power, ``guard``.

    The policy with its network replaced by one constant output, ``P_max`` whatever it
    observes: what the guard does alone, the baseline that tells whether the trained actor
    adds anything to its guard (docs/train.md, "What the actor asks for"). Everything else
    (the guard with its filter and hold, the rate bound, the observation) is the policy's.

    Parameters
    ----------
    actor
        The policy (raises :class:`ConfigError` if it has no coast guard: full power alone
        would be no controller).
    """
    if actor.coast_guard is None:
        raise ConfigError(
            "the guard controller is a policy's coast guard alone, and this policy has none"
            " ([env] coast_guard): validate with --controllers rl,idm"
        )
    constant = replace(
        actor,
        weights=(np.zeros((1, actor.input_size)),),
        biases=(np.array([GUARD_ALONE_BIAS]),),
    )
    return RLController(constant, name="guard")


def idm_params(
    mode_s: float, time_gap_s: float | None = None, desired_speed_ms: float | None = None
) -> IDMParams:
    """The IDM baselines' law in validation: :class:`IDMParams`, its time gap the reward's mode.

    Parameters
    ----------
    mode_s
        The mode of the scoring reward's lognormal, s: the time gap unless ``time_gap_s``.
    time_gap_s
        Another desired time gap, s (``None``: ``mode_s``).
    desired_speed_ms
        Another desired speed through the water, m/s (``None``: :class:`IDMParams`' own).
    """
    params = IDMParams(time_gap_s=mode_s if time_gap_s is None else time_gap_s)
    if desired_speed_ms is not None:
        params = replace(params, desired_speed_ms=desired_speed_ms)
    return params


def bounded_idm(
    vessel: dynamics.VesselParams, actor: NumpyActor, params: IDMParams
) -> IDMController:
    """The IDM under a policy's power-rate bound: the baseline at the policy's comfort.

    The default IDM changes its power as fast as its law asks (an RMS rate of some 80 kW/s
    in the AR(1) episodes, against the policy's bound of about 10 kW/s), so its reward and
    safety come at a comfort the policy is not allowed. This one asks for the IDM's power,
    then moves towards it no faster than the policy's bound (rise and cut) over the
    policy's step (:func:`ais_follow.sim.simulator.rate_limited_power_w`), named
    ``idm_bounded``.

    Parameters
    ----------
    vessel
        The follower.
    actor
        The policy whose bound is taken (raises :class:`ConfigError` if it has none).
    params
        The IDM's law (:func:`idm_params`).
    """
    if actor.power_rate_limit_w_s <= 0:
        raise ConfigError(
            "idm_bounded takes the policy's power-rate bound, and this policy has none"
            " (power_rate_limit_w_s 0): validate with --controllers idm"
        )
    return IDMController(
        vessel,
        params,
        name="idm_bounded",
        power_rate_limit_w_s=actor.power_rate_limit_w_s,
        power_cut_rate_limit_w_s=actor.power_cut_rate_limit_w_s,
        dt_s=actor.control_dt_s,
    )


def reset_controller(controller: Controller | None) -> None:
    """Start a run afresh: a controller with memory (the safety filter) forgets it."""
    reset = getattr(controller, "reset", None)
    if callable(reset):
        reset()


CLOSING_SPEED_FLOOR_MS = 1e-3
"""Closing speed below which a follower needs no prediction, m/s (over the horizon it closes
less than this times ``horizon_s``)."""


def coasting_min_gap(
    vessel: dynamics.VesselParams,
    state: FollowerState,
    params: SafetyFilterParams,
    leader_decel_ms2: np.ndarray | float = 0.0,
) -> np.ndarray:
    """The smallest gap ahead if both engines went to zero now and stayed there, m.

    The worst a leader of the same vessel can do without reversing is to cut its power; the
    follower then coasts too. A leader seen braking harder than that (``leader_decel_ms2``,
    m/s^2, positive for braking) is assumed to go on braking so, down to
    ``params.leader_floor_ms`` through the water. Both are integrated with the simulator's step
    (:func:`ais_follow.sim.dynamics.step`, ``params.step_s``) over ``params.horizon_s`` in
    the river the follower is in now, from the follower's speed over ground, its leader's
    and the gap; the result is the minimum of the predicted gap, the current gap included.
    Followers not faster than their leader by :data:`CLOSING_SPEED_FLOOR_MS` keep their
    current gap.
    """
    lowest = np.asarray(state.gap_m, float).copy()
    speed = np.asarray(state.speed_ms, float)
    leader = np.asarray(state.leader_speed_ms, float)
    closing = np.flatnonzero(speed - leader > CLOSING_SPEED_FLOOR_MS)
    if closing.size == 0:
        return lowest
    n = closing.size
    speeds = np.concatenate([speed[closing], leader[closing]])
    river = dynamics.RiverGeometry(
        *(
            np.tile(np.broadcast_to(np.asarray(a, float), speed.shape)[closing], 2)
            for a in (state.depth_below_keel_m, state.cross_section_m2, state.stream_ms)
        )
    )
    braking = np.broadcast_to(np.asarray(leader_decel_ms2, float), speed.shape)[closing]
    floor = np.minimum(leader[closing], river.stream_ms[n:] + params.leader_floor_ms)
    gap = lowest[closing]
    least = gap.copy()
    dt = params.step_s
    position, power = np.zeros_like(speeds), np.zeros_like(speeds)
    for _ in range(math.ceil(params.horizon_s / dt)):
        # the simulator's own step: semi-implicit where the speed nears the limit speed
        new, position, _ = dynamics.step(vessel, power, speeds, position, river, dt)
        new = np.maximum(new, np.minimum(speeds, river.stream_ms))  # coasting ends at rest
        new[n:] = np.minimum(new[n:], np.maximum(speeds[n:] - braking * dt, floor))
        gap = gap + ((new[n:] + speeds[n:]) - (new[:n] + speeds[:n])) * dt / 2.0
        least = np.minimum(least, gap)
        speeds = new
    lowest[closing] = least
    return lowest


@dataclass
class SafetyFilter:
    """A controller with a stopping-distance guard: the rule a deployment adds.

    Each step the filter predicts the minimum gap if both engines went to zero now
    (:func:`coasting_min_gap`: the leader cuts its power, the follower coasts). At or below
    ``min_gap_m`` it forces zero power; in the ``band_m`` above it, it caps the power
    linearly from 0 to ``P_max``; above that the controller's power passes unchanged. A
    follower that predicts a gap above ``min_gap_m`` so coasts before it could close below
    it, as long as its leader slows no faster than coasting and the river does not change
    much on the way (the prediction holds the river where the follower is). A policy is
    judged without the filter.
    """

    controller: Controller
    vessel: dynamics.VesselParams
    params: SafetyFilterParams = field(default_factory=SafetyFilterParams)
    name: str = ""
    _leader_speed_ms: np.ndarray | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.name:
            self.name = f"{self.controller.name}+filter"

    def reset(self) -> None:
        """Forget the leaders' last speeds (a new run starts)."""
        self._leader_speed_ms = None
        reset_controller(self.controller)

    @property
    def last_guard_trace(self) -> GuardTrace | None:
        """The filtered controller's :class:`GuardTrace` (the filter's own cap not in it)."""
        return guard_trace(self.controller)

    def leader_decel_ms2(self, state: FollowerState) -> np.ndarray:
        """Each leader's deceleration since the last call, m/s^2 (0 on a run's first call)."""
        now = np.asarray(state.leader_speed_ms, float)
        before, self._leader_speed_ms = self._leader_speed_ms, now.copy()
        if before is None or before.shape != now.shape:
            return np.zeros_like(now)
        return np.maximum((before - now) / self.params.control_step_s, 0.0)

    def __call__(self, state: FollowerState) -> np.ndarray:
        """Engine power for each follower, W: the controller's, capped by the rule."""
        wanted = np.asarray(self.controller(state), float)
        braking = self.leader_decel_ms2(state)
        predicted = coasting_min_gap(self.vessel, state, self.params, braking)
        margin = (predicted - self.params.min_gap_m) / self.params.band_m
        return np.minimum(wanted, np.clip(margin, 0.0, 1.0) * self.vessel.p_max_w)
