"""A batch of vessel-following episodes: follower dynamics, AR(1) leader and river, reward.

This is the one implementation of the training environment's physics and bookkeeping; the
gymnasium environment (:mod:`ais_follow.sim.env`) is a single-episode view of it, and scenario
runs use it with many followers at once. The step is a pure function of arrays
(:func:`step_batch`) with the random numbers passed in; :class:`FollowingSimulator` runs it
under numpy, :mod:`ais_follow.sim.jax_backend` jitted under JAX.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, NamedTuple

import numpy as np

from ais_follow.arrays import namespace
from ais_follow.errors import ConfigError
from ais_follow.reward.function import RewardConfig
from ais_follow.sim import dynamics
from ais_follow.sim.observation import FollowerState, ObservationSpec, coast_gap_m
from ais_follow.sim.processes import (
    ADVANCE_DRAWS,
    ProcessConfig,
    ProcessState,
    advance,
    initial_state,
)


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
    coast_gap_observation
        Append the gap left if the follower cut its power now and coasted behind a leader
        holding its speed, over ``g_scale_m`` (not in the study; after the time gap where
        both are on; :func:`ais_follow.sim.observation.coast_gap_m`).
    leader_accel_observation
        Append the leader's acceleration over ground (its change of speed in the last step
        over the step; 0 at the start) over ``accel_scale_ms2`` (not in the study; last).
    accel_scale_ms2
        Scale of the leader-acceleration observation, m/s^2.
    power_rate_limit_w_s
        Largest change of the follower's engine power, W/s (0: none, the study's engine, whose
        power follows the action at once). The power the action asks for is moved towards
        by at most ``power_rate_limit_w_s * dt_s`` per step
        (:func:`rate_limited_power_w`), as an engine governor's load ramp does. A policy
        trained with it keeps it (``policy.json``'s ``action``) and applies it itself in
        validation, whose world has none.
    power_cut_rate_limit_w_s
        Largest decrease of the power, W/s, where it differs from the increase (0: the same,
        ``power_rate_limit_w_s``; only with ``power_rate_limit_w_s`` set). A diesel engine's
        load-up programme ramps the load up slowly to spare the engine, while the load may
        be shed fast: a bound with a faster cut builds closing speed slowly and sheds it
        quickly.
    coast_guard
        Cap the power asked for by the coast guard (not in the study; :class:`CoastGuard`,
        :func:`coast_guard_cap_w`): an analytic rule on the action, as SECRM's (Shi et al.
        2023), that lowers the power the nearer the follower's guard gap (the gap left after
        cutting at the cut's bound and coasting behind a leader holding its speed) comes to
        ``coast_guard_min_gap_m``. Part of the policy, like the rate bound: kept in
        ``policy.json`` and applied by the policy in validation.
    coast_guard_min_gap_m
        Guard gap at or below which the power asked for is capped at 0, m.
    coast_guard_band_m
        Above ``coast_guard_min_gap_m``, the band in which the cap rises linearly from 0 to
        ``P_max``, m.
    coast_guard_hold
        Keep the guard's cap from falling below the power that holds the follower at
        ``coast_guard_hold_speed_ms`` over ground, or at the leader's speed where that is
        lower (:func:`coast_guard_hold_w`): without it a guard whose margin was broken (by a
        leader that slowed) holds the power at 0 until the gap is back, and at zero power
        against the stream the follower drifts backwards. Holding a speed no higher than the
        leader's closes no gap.
    coast_guard_hold_speed_ms
        Speed over ground the hold keeps the follower at, at most (the leader's if lower), m/s.
    coast_guard_hold_time_s
        Time constant of the hold: the floor is the power that accelerates the follower by
        its shortfall below the hold speed over this time, s; above the hold speed by more
        than its coasting deceleration times this, the floor is 0.
    coast_guard_time_gap_s
        Time headway of the guard, s (0: none): its margin grows to ``coast_guard_min_gap_m
        + coast_guard_time_gap_s * v`` with the follower's speed over ground ``v``, a
        constant-time-headway spacing as adaptive cruise control uses for string stability,
        where a fixed margin is a constant spacing.
    coast_guard_leader_slowdown_ms
        Speed the guard allows the leader to lose at once, m/s (0: none, a leader holding
        its speed): the guard gap is the gap left behind a leader this much slower over
        ground (:func:`coast_guard_gap_m`). Coasting sheds little speed at low speed (at
        3 m/s in 2 m of water about 0.007 m/s^2), so the margin this adds grows as the
        follower slows, where a time headway's shrinks.
    coast_guard_leader_decel_filter_s
        Time constant of the low-pass filter on the leader's acceleration the guard reads its
        slowing from, s (0: none, the slowdown is always ``coast_guard_leader_slowdown_ms``).
        With it, the slowdown allowed for is the filtered deceleration times
        ``coast_guard_leader_decel_horizon_s``, at most ``coast_guard_leader_slowdown_ms``
        (:func:`guard_leader_speed_ms`): the study's AR(1) leader changes its speed by
        0.18 m/s a step (innovation standard deviation), so a one-step deceleration is mostly
        noise.
    coast_guard_leader_decel_horizon_s
        How long the guard takes a leader to go on slowing at its filtered deceleration, s.
    coast_guard_leader_coast_floor_ms
        Speed through the water the guard takes the leader to coast down to, m/s (0: none, a
        leader holding its speed): the guard gap is the gap left if the leader cut its power
        when the follower does and coasted like it (:func:`coast_guard_gap_m`). Followers at
        the leader's speed lose no margin to it (both coast alike); a faster follower loses
        the leader's speed above the floor times the time it needs to coast down to the
        leader's speed, and a follower at high power what the leader sheds over its cut. The
        study's AR(1) leader is kept at 2 m/s through the water at least.
    coast_guard_leader_coast_ramp_share
        Share of the follower's cut, from its end, over which the guard takes the leader to
        coast already, in [0, 1] (with ``coast_guard_leader_coast_floor_ms``; 1: the whole
        cut, the leader cuts its power when the follower does; 0: the leader holds its speed
        until the follower's power is out, then both coast). The floor's margin grows with
        the follower's power (a longer cut, more for the leader to shed over it), which holds
        an accelerating follower back; a smaller share takes less of it.
    coast_guard_fixed_point_cap
        Cap the power also at the power that, taken as the follower's, keeps its own place in
        the band (:func:`coast_guard_cap_w`). The guard gap falls as the power it is taken at
        rises; where it falls steeply (a coast floor: the leader sheds speed over the whole
        cut) the cap at the present power swings the power up and down at the rate bound;
        the fixed point does not move with the power (one Newton step from it, tested: the
        power settles behind steady leaders).
    coast_guard_max_squat_m
        Squat the guard keeps the follower's at, at most, m (0: no squat cap): the cap is
        never above the power that steers the follower's speed through the water to the
        speed of this Barrass squat (:func:`coast_guard_squat_cap_w`). The AR(1) depth jumps
        by 0.62 m a step (innovation standard deviation) and the validation world keeps it at
        0.3 m at least, so the cap is set below that, with a margin for a stream turning
        against the follower; a stream that turns faster than coasting sheds speed still
        takes the follower above it (measured in docs/train.md: fewer groundings, not none).
    coast_guard_squat_time_s
        Time constant of the squat cap, s: it asks for the follower's excess speed through
        the water over the squat's speed to be shed over this time.
    coast_guard_squat_stream_share
        Share of a stream running with the follower that the squat cap takes as gone, in
        [0, 1) (0: the stream as it is): a following stream that weakens raises the speed
        through the water at once, and the AR(1) stream reverts towards 0 (its expected
        share gone after ``H`` seconds is ``1 - phi^H``: 0.34 after 60 s at the study's
        ``phi`` 0.993 per s). A stream against the follower is taken as it is.
    coast_guard_squat_stream_fall_ms
        Fall of the stream along the travel the squat cap allows for at once, m/s (0: none):
        the cap takes the follower's speed through the water as this much faster, whichever
        way the stream runs. In the AR(1) world the stream can turn against the follower by
        2 m/s or more within 40 s, faster than coasting sheds speed, while the river is
        narrow and the depth at its floor (docs/train.md, "The chance of passing the AR(1)
        targets, and where the groundings come from").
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
    coast_gap_observation: bool = False
    leader_accel_observation: bool = False
    accel_scale_ms2: float = 0.02
    power_rate_limit_w_s: float = 0.0
    power_cut_rate_limit_w_s: float = 0.0
    coast_guard: bool = False
    coast_guard_min_gap_m: float = 150.0
    coast_guard_band_m: float = 150.0
    coast_guard_hold: bool = False
    coast_guard_hold_speed_ms: float = 0.3
    coast_guard_hold_time_s: float = 60.0
    coast_guard_time_gap_s: float = 0.0
    coast_guard_leader_slowdown_ms: float = 0.0
    coast_guard_leader_decel_filter_s: float = 0.0
    coast_guard_leader_decel_horizon_s: float = 60.0
    coast_guard_leader_coast_floor_ms: float = 0.0
    coast_guard_leader_coast_ramp_share: float = 1.0
    coast_guard_fixed_point_cap: bool = False
    coast_guard_max_squat_m: float = 0.0
    coast_guard_squat_time_s: float = 30.0
    coast_guard_squat_stream_share: float = 0.0
    coast_guard_squat_stream_fall_ms: float = 0.0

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
        scales = ("v_scale_ms", "g_scale_m", "h_scale_m", "a_scale_m2", "t_scale_s")
        for name in (*scales, "accel_scale_ms2"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be positive")
        check_rate_limits(self.power_rate_limit_w_s, self.power_cut_rate_limit_w_s)
        if self.coast_guard_hold and not self.coast_guard:
            raise ConfigError("coast_guard_hold is the coast guard's: set coast_guard = true too")
        guard_only = {  # each setting of the guard's and its value when off
            "coast_guard_time_gap_s": 0.0,
            "coast_guard_leader_slowdown_ms": 0.0,
            "coast_guard_leader_decel_filter_s": 0.0,
            "coast_guard_leader_coast_floor_ms": 0.0,
            "coast_guard_leader_coast_ramp_share": 1.0,
            "coast_guard_fixed_point_cap": False,
            "coast_guard_max_squat_m": 0.0,
            "coast_guard_squat_stream_share": 0.0,
            "coast_guard_squat_stream_fall_ms": 0.0,
        }
        for name, off in guard_only.items():
            if getattr(self, name) != off and not self.coast_guard:
                raise ConfigError(f"{name} is the coast guard's: set coast_guard = true too")
        check_leader_filter_step(self.coast_guard_leader_decel_filter_s, self.dt_s)
        if self.coast_guard:
            self.coast_guard_params()  # validates the guard's gaps

    def coast_guard_params(self) -> CoastGuard | None:
        """The coast guard of this environment (``None`` without one)."""
        if not self.coast_guard:
            return None
        cut = self.power_cut_rate_limit_w_s or self.power_rate_limit_w_s
        hold = self.coast_guard_hold
        return CoastGuard(
            self.vessel,
            self.coast_guard_min_gap_m,
            self.coast_guard_band_m,
            cut,
            hold_speed_ms=self.coast_guard_hold_speed_ms if hold else None,
            hold_time_s=self.coast_guard_hold_time_s if hold else None,
            time_gap_s=self.coast_guard_time_gap_s,
            leader_slowdown_ms=self.coast_guard_leader_slowdown_ms,
            leader_decel_filter_s=self.coast_guard_leader_decel_filter_s,
            leader_decel_horizon_s=(
                self.coast_guard_leader_decel_horizon_s
                if self.coast_guard_leader_decel_filter_s
                else 0.0
            ),
            leader_coast_floor_ms=self.coast_guard_leader_coast_floor_ms,
            leader_coast_ramp_share=self.coast_guard_leader_coast_ramp_share,
            fixed_point_cap=self.coast_guard_fixed_point_cap,
            max_squat_m=self.coast_guard_max_squat_m or None,
            squat_time_s=self.coast_guard_squat_time_s if self.coast_guard_max_squat_m else None,
            squat_stream_share=self.coast_guard_squat_stream_share,
            squat_stream_fall_ms=self.coast_guard_squat_stream_fall_ms,
        )


@dataclass(frozen=True)
class CoastGuard:
    """An analytic cap on the engine power from the gap left after cutting and coasting.

    Parameters
    ----------
    vessel
        The follower whose coasting the guard predicts.
    min_gap_m
        Guard gap (:func:`coast_guard_gap_m`) at or below which the power is capped at 0, m.
    band_m
        Above ``min_gap_m``, the band in which the cap rises linearly from 0 to ``P_max``, m.
    cut_rate_w_s
        Largest decrease of the engine power, W/s, the prediction allows for (0: the power
        can be cut at once).
    hold_speed_ms
        Speed over ground the cap holds the follower at, at most (the leader's if lower), m/s
        (``None``: no hold; :func:`coast_guard_hold_w`).
    hold_time_s
        Time constant of the hold, s (set with ``hold_speed_ms``, ``None`` without).
    time_gap_s
        Time headway, s: the margin is ``min_gap_m + time_gap_s * v``, ``v`` the follower's
        speed over ground (clipped at 0), m/s (0: the fixed ``min_gap_m``).
    leader_slowdown_ms
        Speed over ground the leader is allowed to lose at once, m/s (0: a leader holding its
        speed; :func:`coast_guard_gap_m`); with a filter, the most it is allowed to lose.
    leader_decel_filter_s
        Time constant of the filter on the leader's acceleration, s (0: none; the slowdown
        is then always ``leader_slowdown_ms``; :func:`filtered_leader_accel_ms2`).
    leader_decel_horizon_s
        With a filter, how long the leader is taken to go on slowing at its filtered
        deceleration, s (0 without a filter).
    leader_coast_floor_ms
        Speed through the water a leader is taken to coast down to, m/s (0: a leader holding
        its speed): the prediction has the leader cut its power when the follower does and
        coast as the follower would, down to this speed (:func:`coast_guard_gap_m`).
    leader_coast_ramp_share
        With ``leader_coast_floor_ms``, the share of the follower's cut, from its end, over
        which the leader coasts already, in [0, 1] (1: all of it; 0: the leader holds its
        speed until the follower's power is out; :func:`coasting_leader_over_ramp`).
    fixed_point_cap
        Cap the power also at the cap's fixed point, one Newton step from the present power
        (:func:`coast_guard_cap_w`).
    max_squat_m
        Squat the cap keeps the follower's at, at most, m (``None``: no squat cap;
        :func:`coast_guard_squat_cap_w`).
    squat_time_s
        Time constant of the squat cap, s (set with ``max_squat_m``, ``None`` without).
    squat_stream_share
        Share of a stream running with the follower that the squat cap takes as gone, in
        [0, 1) (0: none; only with ``max_squat_m``; :func:`coast_guard_squat_cap_w`).
    squat_stream_fall_ms
        Fall of the stream along the travel the squat cap allows for at once, m/s (0: none;
        only with ``max_squat_m``; :func:`coast_guard_squat_cap_w`).
    """

    vessel: dynamics.VesselParams
    min_gap_m: float = 150.0
    band_m: float = 150.0
    cut_rate_w_s: float = 0.0
    hold_speed_ms: float | None = None
    hold_time_s: float | None = None
    time_gap_s: float = 0.0
    leader_slowdown_ms: float = 0.0
    leader_decel_filter_s: float = 0.0
    leader_decel_horizon_s: float = 0.0
    leader_coast_floor_ms: float = 0.0
    leader_coast_ramp_share: float = 1.0
    fixed_point_cap: bool = False
    max_squat_m: float | None = None
    squat_time_s: float | None = None
    squat_stream_share: float = 0.0
    squat_stream_fall_ms: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_gap_m) and self.min_gap_m >= 0):
            raise ConfigError(
                f"coast_guard_min_gap_m must be finite and >= 0, got {self.min_gap_m}"
            )
        if not (math.isfinite(self.band_m) and self.band_m > 0):
            raise ConfigError(f"coast_guard_band_m must be finite and positive, got {self.band_m}")
        if not (math.isfinite(self.cut_rate_w_s) and self.cut_rate_w_s >= 0):
            raise ConfigError(
                f"the coast guard's cut_rate_w_s must be finite and >= 0, got {self.cut_rate_w_s}"
            )
        if not (math.isfinite(self.time_gap_s) and self.time_gap_s >= 0):
            raise ConfigError(
                f"coast_guard_time_gap_s must be finite and >= 0, got {self.time_gap_s}"
            )
        if not (math.isfinite(self.leader_slowdown_ms) and self.leader_slowdown_ms >= 0):
            raise ConfigError(
                "coast_guard_leader_slowdown_ms must be finite and >= 0, got "
                f"{self.leader_slowdown_ms}"
            )
        self._check_leader_filter()
        self._check_coast_floor()
        self._check_squat_cap()
        if (self.hold_speed_ms is None) != (self.hold_time_s is None):
            raise ConfigError("the coast guard's hold needs both hold_speed_ms and hold_time_s")
        if self.hold_speed_ms is not None:
            if not (math.isfinite(self.hold_speed_ms) and self.hold_speed_ms >= 0):
                raise ConfigError(
                    f"coast_guard_hold_speed_ms must be finite and >= 0, got {self.hold_speed_ms}"
                )
            if not (math.isfinite(self.hold_time_s) and self.hold_time_s > 0):
                raise ConfigError(
                    f"coast_guard_hold_time_s must be finite and positive, got {self.hold_time_s}"
                )

    def _check_coast_floor(self) -> None:
        """Raise :class:`ConfigError` unless the coast floor and its ramp share are valid."""
        floor = self.leader_coast_floor_ms
        if not (math.isfinite(floor) and floor >= 0):
            raise ConfigError(
                f"coast_guard_leader_coast_floor_ms must be finite and >= 0, got {floor}"
            )
        share = self.leader_coast_ramp_share
        if not 0.0 <= share <= 1.0:
            raise ConfigError(
                f"coast_guard_leader_coast_ramp_share must be within 0 and 1, got {share}"
            )
        if share != 1.0 and not floor:
            raise ConfigError(
                "coast_guard_leader_coast_ramp_share is the coast floor's: set"
                " coast_guard_leader_coast_floor_ms > 0 too"
            )

    def _check_squat_cap(self) -> None:
        """Raise :class:`ConfigError` unless the squat cap is off or complete and positive."""
        if (self.max_squat_m is None) != (self.squat_time_s is None):
            raise ConfigError("the coast guard's squat cap needs both max_squat_m and squat_time_s")
        for name in ("max_squat_m", "squat_time_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ConfigError(f"coast_guard_{name} must be finite and positive, got {value}")
        share = self.squat_stream_share
        if not 0.0 <= share < 1.0:
            raise ConfigError(
                f"coast_guard_squat_stream_share must be at least 0 and below 1, got {share}"
            )
        if share > 0 and self.max_squat_m is None:
            raise ConfigError(
                "coast_guard_squat_stream_share is the squat cap's: set coast_guard_max_squat_m"
                " > 0 too"
            )
        fall = self.squat_stream_fall_ms
        if not (math.isfinite(fall) and fall >= 0):
            raise ConfigError(
                f"coast_guard_squat_stream_fall_ms must be finite and >= 0, got {fall}"
            )
        if fall > 0 and self.max_squat_m is None:
            raise ConfigError(
                "coast_guard_squat_stream_fall_ms is the squat cap's: set"
                " coast_guard_max_squat_m > 0 too"
            )

    def _check_leader_filter(self) -> None:
        """Raise :class:`ConfigError` unless the leader filter is off or complete."""
        for name in ("leader_decel_filter_s", "leader_decel_horizon_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"coast_guard_{name} must be finite and >= 0, got {value}")
        if self.leader_decel_filter_s > 0 and not (
            self.leader_decel_horizon_s > 0 and self.leader_slowdown_ms > 0
        ):
            raise ConfigError(
                "coast_guard_leader_decel_filter_s needs a positive "
                "coast_guard_leader_decel_horizon_s and coast_guard_leader_slowdown_ms (the "
                "most slowdown allowed for)"
            )

    @property
    def filters_leader(self) -> bool:
        """Whether the guard reads the leader's slowing from a filtered acceleration."""
        return self.leader_decel_filter_s > 0

    def to_json(self) -> dict[str, Any]:
        """The ``action.coast_guard`` block of ``policy.json``."""
        block = {
            "min_gap_m": self.min_gap_m,
            "band_m": self.band_m,
            "cut_rate_w_s": self.cut_rate_w_s,
            "vessel": asdict(self.vessel),
        }
        if self.hold_speed_ms is not None:
            block |= {"hold_speed_ms": self.hold_speed_ms, "hold_time_s": self.hold_time_s}
        if self.time_gap_s > 0:
            block["time_gap_s"] = self.time_gap_s
        if self.leader_slowdown_ms > 0:
            block["leader_slowdown_ms"] = self.leader_slowdown_ms
        if self.filters_leader:
            block["leader_decel_filter_s"] = self.leader_decel_filter_s
            block["leader_decel_horizon_s"] = self.leader_decel_horizon_s
        if self.leader_coast_floor_ms > 0:
            block["leader_coast_floor_ms"] = self.leader_coast_floor_ms
        if self.leader_coast_ramp_share != 1.0:
            block["leader_coast_ramp_share"] = self.leader_coast_ramp_share
        if self.fixed_point_cap:
            block["fixed_point_cap"] = True
        if self.max_squat_m is not None:
            block |= {"max_squat_m": self.max_squat_m, "squat_time_s": self.squat_time_s}
        if self.squat_stream_share > 0:
            block["squat_stream_share"] = self.squat_stream_share
        if self.squat_stream_fall_ms > 0:
            block["squat_stream_fall_ms"] = self.squat_stream_fall_ms
        return block

    @classmethod
    def from_json(cls, block: Any) -> CoastGuard:
        """Read an ``action.coast_guard`` block (raises :class:`ConfigError`).

        Blocks written before the hold have none (``hold_speed_ms`` and ``hold_time_s``
        absent), blocks without ``time_gap_s`` a fixed margin and blocks without
        ``leader_slowdown_ms`` or ``leader_coast_floor_ms`` a leader holding its speed (and
        no filter); blocks without ``leader_coast_ramp_share`` a leader coasting over the
        whole cut; blocks without ``max_squat_m`` and ``squat_time_s`` no squat cap, and
        blocks without ``squat_stream_share`` or ``squat_stream_fall_ms`` a squat cap on the
        stream as it is.
        """
        try:
            optional = (
                "hold_speed_ms",
                "hold_time_s",
                "time_gap_s",
                "leader_slowdown_ms",
                "leader_decel_filter_s",
                "leader_decel_horizon_s",
                "leader_coast_floor_ms",
                "leader_coast_ramp_share",
                "max_squat_m",
                "squat_time_s",
                "squat_stream_share",
                "squat_stream_fall_ms",
            )
            given: dict[str, Any] = {name: float(block[name]) for name in optional if name in block}
            if "fixed_point_cap" in block:
                if not isinstance(block["fixed_point_cap"], bool):
                    raise TypeError("fixed_point_cap must be true or false")
                given["fixed_point_cap"] = block["fixed_point_cap"]
            return cls(
                dynamics.VesselParams(**dict(block["vessel"])),
                float(block["min_gap_m"]),
                float(block["band_m"]),
                float(block["cut_rate_w_s"]),
                **given,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(
                "'action.coast_guard' needs 'min_gap_m', 'band_m', 'cut_rate_w_s' and 'vessel'"
                " (and, for a hold, both 'hold_speed_ms' and 'hold_time_s'; for a squat cap,"
                " both 'max_squat_m' and 'squat_time_s')"
            ) from exc


def coast_guard_gap_m(
    guard: CoastGuard, state: FollowerState, resistance: GuardResistance | None = None
) -> np.ndarray:
    """The gap left if the follower cut its power now, within the cut's bound, and coasted, m.

    Without a cut bound, :func:`ais_follow.sim.observation.coast_gap_m` (a leader holding its
    speed, the river as it is at the follower). With one, the power falls linearly to zero
    over ``P / guard.cut_rate_w_s`` seconds first. Over that ramp the follower is taken to
    hold its speed where it would slow (it slows, so this errs towards more closing) and to
    gain speed at its acceleration at half its power and its present speed where it would
    gain (thrust is concave in power and resistance grows with speed, so this errs the same
    way); the distance closed over the ramp and the coasting closing from the ramp's end
    speed (:func:`ais_follow.sim.dynamics.coasting_closing_m`) come off the gap. With
    ``guard.leader_slowdown_ms``, all of it behind a leader that slowed by so much at once
    (:func:`guard_leader_speed_ms`). With ``guard.leader_coast_floor_ms``, the leader cuts
    its power now too and coasts down to that speed through the water
    (:func:`coasting_leader_over_ramp` over the ramp, then
    :func:`ais_follow.sim.dynamics.coasting_closing_m` with the floor).

    Parameters
    ----------
    guard
        The guard.
    state
        What the followers sense (numpy or JAX arrays; the power may carry a new leading axis
        that the other fields broadcast against).
    resistance
        :func:`guard_resistance` of ``state`` without that axis, where the caller has it
        (``None``: evaluated here). :func:`coast_guard_cap_w` shares it with its other parts.
    """
    predicted = _with_predicted_leader(guard, state)
    if resistance is None:
        resistance = _resistance_at(guard, predicted)
    return _guard_gap_m(guard, predicted, resistance)


def _with_predicted_leader(guard: CoastGuard, state: FollowerState) -> FollowerState:
    """``state`` with the leader's speed the guard predicts (:func:`guard_leader_speed_ms`)."""
    if guard.leader_slowdown_ms > 0:
        return replace(state, leader_speed_ms=guard_leader_speed_ms(guard, state))
    return state


def _coasts_over_a_cut(guard: CoastGuard) -> bool:
    """Whether the guard gap is its own (a cut bound or a coast floor), not the coast gap's."""
    return guard.cut_rate_w_s > 0 or bool(guard.leader_coast_floor_ms)


class GuardResistance(NamedTuple):
    """The resistance the guard's parts share, N (``None`` where no part needs it).

    ``follower_n`` is at the follower's speed through the water, for its gain over the cut,
    the hold and the squat cap; ``leader_n`` at the leader's predicted speed through the
    water, for its coasting over the cut. Neither depends on the power, so the fixed point's
    two states share them too.
    """

    follower_n: np.ndarray | None
    leader_n: np.ndarray | None


def guard_resistance(guard: CoastGuard, state: FollowerState) -> GuardResistance:
    """The resistance the guard's parts need, evaluated once, N (:class:`GuardResistance`).

    At the follower's speed through the water and at the leader's as the guard predicts it
    (:func:`guard_leader_speed_ms`); :func:`coast_guard_cap_w` passes it to the guard gap
    (both of the fixed point's states), the hold and the squat cap.

    Parameters
    ----------
    guard
        The guard.
    state
        What the followers sense (numpy or JAX arrays).
    """
    return _resistance_at(guard, _with_predicted_leader(guard, state))


def _resistance_at(guard: CoastGuard, predicted: FollowerState) -> GuardResistance:
    """:func:`guard_resistance` of a state whose leader's speed is already the predicted one.

    Under numpy the follower's and the leader's speeds are stacked on a new leading axis and
    evaluated in one call: a small batch's step is bound by the calls' overhead. Under JAX
    they are two calls, as the fixed point's two states are (stacking there only copies).

    Parameters
    ----------
    guard
        The guard.
    predicted
        What the followers sense, the leader's speed as the guard predicts it
        (:func:`_with_predicted_leader`).
    """
    vessel, river = guard.vessel, predicted.river
    xp = namespace(predicted.speed_ms, predicted.leader_speed_ms, predicted.stream_ms)
    stream = xp.asarray(predicted.stream_ms, float)
    needs_follower = _coasts_over_a_cut(guard) or (
        guard.hold_speed_ms is not None or guard.max_squat_m is not None
    )
    follower = xp.asarray(predicted.speed_ms, float) - stream if needs_follower else None
    leader = None
    if guard.leader_coast_floor_ms:
        leader = xp.asarray(predicted.leader_speed_ms, float) - stream
    if follower is not None and leader is not None and xp is np:
        both = dynamics.resistance(vessel, np.stack(np.broadcast_arrays(follower, leader)), river)
        return GuardResistance(both["total"][0], both["total"][1])

    def total(speed: Any) -> Any:
        return None if speed is None else dynamics.resistance(vessel, speed, river)["total"]

    return GuardResistance(total(follower), total(leader))


def _guard_gap_m(
    guard: CoastGuard, state: FollowerState, resistance: GuardResistance
) -> np.ndarray:
    """:func:`coast_guard_gap_m` from the predicted state and the shared resistance, m.

    Parameters
    ----------
    guard
        The guard.
    state
        What the followers sense, the leader's speed as the guard predicts it
        (:func:`_with_predicted_leader`; its power may carry a new leading axis that the
        other fields broadcast against).
    resistance
        The resistance at the follower's and the leader's speeds (:func:`guard_resistance`).
    """
    floor = guard.leader_coast_floor_ms
    if not _coasts_over_a_cut(guard):
        return coast_gap_m(guard.vessel, state)
    xp = namespace(state.speed_ms, state.leader_speed_ms, state.gap_m, state.power_w)
    speed = xp.asarray(state.speed_ms, float)
    power = xp.maximum(xp.asarray(state.power_w, float), 0.0)
    ramp_s = power / guard.cut_rate_w_s if guard.cut_rate_w_s > 0 else xp.zeros_like(power)
    gain = dynamics.acceleration(
        guard.vessel, power / 2.0, speed, state.river, resistance_n=resistance.follower_n
    )
    gain = xp.maximum(gain, 0.0)
    end_speed = speed + gain * ramp_s
    leader_end, leader_run_m = _coasting_leader(guard, state, ramp_s, resistance.leader_n)
    ramp_closing = speed * ramp_s + gain * ramp_s**2 / 2.0 - leader_run_m
    coasting = dynamics.coasting_closing_m(
        guard.vessel, end_speed, leader_end, state.river, leader_floor_ms=floor
    )
    return xp.asarray(state.gap_m, float) - ramp_closing - coasting


def coasting_leader_over_ramp(
    guard: CoastGuard, state: FollowerState, ramp_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The leader's speed over ground (m/s) after the follower's cut and its run over it (m).

    A leader holding its speed without ``guard.leader_coast_floor_ms``. With it, the leader
    holds its speed over the first ``1 - guard.leader_coast_ramp_share`` of the cut, then cuts
    its power and slows at its coasting deceleration where it is (at the follower's river, a
    vessel like the follower) until it is down to the floor through the water; the
    deceleration is held at its present value, which overstates the slowing (coasting sheds
    less as the speed falls) and so errs towards more closing.

    Parameters
    ----------
    guard
        The guard.
    state
        What the followers sense (numpy or JAX arrays; the leader's speed as the guard
        predicts behind, :func:`guard_leader_speed_ms`).
    ramp_s
        How long the follower's cut takes, s.
    """
    return _coasting_leader(guard, state, ramp_s, None)


def _coasting_leader(
    guard: CoastGuard, state: FollowerState, ramp_s: np.ndarray, resistance_n: Any
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`coasting_leader_over_ramp` with the leader's resistance given.

    ``resistance_n`` is the resistance at the leader's speed through the water, N (``None``:
    evaluated here).
    """
    xp = namespace(state.leader_speed_ms, ramp_s)
    leader = xp.asarray(state.leader_speed_ms, float)
    if not guard.leader_coast_floor_ms:
        return leader, leader * ramp_s
    floor = xp.minimum(leader, xp.asarray(state.stream_ms, float) + guard.leader_coast_floor_ms)
    zero = xp.zeros_like(leader)
    coasting = dynamics.acceleration(
        guard.vessel, zero, leader, state.river, resistance_n=resistance_n
    )
    decel = xp.maximum(-coasting, 1e-6)
    coasting_s = guard.leader_coast_ramp_share * ramp_s
    slowing_s = xp.minimum((leader - floor) / decel, coasting_s)
    end = leader - decel * slowing_s
    held_m = leader * (ramp_s - coasting_s)
    coasted_m = leader * slowing_s - decel * slowing_s**2 / 2.0 + end * (coasting_s - slowing_s)
    return end, held_m + coasted_m


def guard_leader_speed_ms(guard: CoastGuard, state: FollowerState) -> np.ndarray:
    """The leader's speed over ground the guard predicts behind, m/s.

    The leader's speed less the slowdown allowed for, but not below
    :data:`ais_follow.sim.dynamics.COAST_LEADER_FLOOR_MS` through the water (where the
    coasting prediction floors it too); a leader already slower keeps its speed. The slowdown
    is ``guard.leader_slowdown_ms``; with a filter (``guard.leader_decel_filter_s``), the
    leader's filtered deceleration (``state.leader_accel_filtered_ms2``, negated) times
    ``guard.leader_decel_horizon_s``, within 0 and ``guard.leader_slowdown_ms``.

    Parameters
    ----------
    guard
        The guard.
    state
        What the followers sense (numpy or JAX arrays).
    """
    xp = namespace(state.leader_speed_ms, state.stream_ms)
    leader = xp.asarray(state.leader_speed_ms, float)
    floor = xp.minimum(leader, xp.asarray(state.stream_ms, float) + dynamics.COAST_LEADER_FLOOR_MS)
    slowdown = guard.leader_slowdown_ms
    if guard.filters_leader:
        if state.leader_accel_filtered_ms2 is None:
            raise ValueError("this coast guard needs the leader's filtered acceleration")
        decel = -xp.asarray(state.leader_accel_filtered_ms2, float)
        slowdown = xp.clip(decel * guard.leader_decel_horizon_s, 0.0, slowdown)
    return xp.maximum(leader - slowdown, floor)


def filtered_leader_accel_ms2(
    previous_ms2: np.ndarray, accel_ms2: np.ndarray, dt_s: float, filter_s: float
) -> np.ndarray:
    """One step of the low-pass filter on the leader's acceleration, m/s^2.

    ``previous + dt / filter_s * (accel - previous)``: an exponential moving average of the
    one-step accelerations with time constant ``filter_s`` (0 at the start, as the
    acceleration is). Behind the study's AR(1) leader (innovations of 0.18 m/s a step) a
    60 s filter leaves about 0.017 m/s^2 of noise.

    Parameters
    ----------
    previous_ms2
        The filtered acceleration before, m/s^2.
    accel_ms2
        The leader's change of speed over ground in the last step over the step, m/s^2.
    dt_s
        Step, s.
    filter_s
        Time constant, s (at least ``dt_s``).
    """
    return previous_ms2 + dt_s / filter_s * (accel_ms2 - previous_ms2)


def coast_guard_cap_w(guard: CoastGuard, state: FollowerState) -> np.ndarray:
    """The most engine power the coast guard allows each follower, W.

    0 at or below a guard gap (:func:`coast_guard_gap_m`) of the margin, rising linearly to
    ``P_max`` over ``guard.band_m`` above it; the margin is ``guard.min_gap_m``, plus
    ``guard.time_gap_s`` times the follower's speed over ground with a time headway. As long
    as the leader holds its speed and the river ahead is like the river here, a follower whose
    guard gap is above ``min_gap_m`` is made to cut before it could close below it (the
    margin is never below ``min_gap_m``); a leader that slows, or a river that changes, is not
    foreseen (the margin is for them). With ``guard.fixed_point_cap`` the cap is at most the
    fixed point too, the share ``s`` of ``P_max`` whose own guard gap lies ``s`` into the
    band, one Newton step from the present power (:func:`_fixed_point_share`): behind a cap
    that falls faster with the present power than the power itself, the power asked for
    would swing at the rate bound around it, while the fixed point does not move with the
    power; the cap at the present power still binds where the power is above the fixed
    point. With a hold (``guard.hold_speed_ms``), the cap is never below
    :func:`coast_guard_hold_w`; with a squat cap (``guard.max_squat_m``), the cap is at most
    :func:`coast_guard_squat_cap_w`, hold or not (grounding is not traded for the gap). The
    parts share one evaluation of the resistance at the follower's and the leader's speeds
    (:func:`guard_resistance`); the values are those of the parts called on their own.

    Parameters
    ----------
    guard
        The guard.
    state
        What the followers sense (numpy or JAX arrays).
    """
    xp = namespace(state.speed_ms, state.gap_m)
    margin = guard.min_gap_m
    if guard.time_gap_s > 0:
        margin = margin + guard.time_gap_s * xp.maximum(xp.asarray(state.speed_ms, float), 0.0)
    resistance = guard_resistance(guard, state)
    if guard.fixed_point_cap:
        share = _fixed_point_cap_share(guard, state, margin, resistance)
    else:
        share = _cap_share(guard, state, margin, resistance)
    cap = share * guard.vessel.p_max_w
    if guard.hold_speed_ms is not None:
        cap = xp.maximum(cap, _hold_w(guard, state, resistance.follower_n))
    if guard.max_squat_m is not None:
        cap = xp.minimum(cap, _squat_cap_w(guard, state, resistance.follower_n))
    return cap


def _cap_share(
    guard: CoastGuard, state: FollowerState, margin: np.ndarray, resistance: GuardResistance
) -> np.ndarray:
    """The cap's share of ``P_max``: the guard gap's place in the band above ``margin`` (m).

    ``state`` and ``resistance`` as :func:`coast_guard_gap_m` takes them.
    """
    xp = namespace(state.speed_ms, state.gap_m)
    gap = coast_guard_gap_m(guard, state, resistance)
    return xp.clip((gap - margin) / guard.band_m, 0.0, 1.0)


FIXED_POINT_STEP = 0.01
"""Share of ``P_max`` the slope of :func:`_fixed_point_share`'s cap is taken over."""


def _fixed_point_cap_share(
    guard: CoastGuard,
    state: FollowerState,
    margin: np.ndarray,
    resistance: GuardResistance,
) -> np.ndarray:
    """The cap's share of ``P_max`` with ``guard.fixed_point_cap``: ``min(c(p), p*)``.

    ``c(p)`` is the cap's share (:func:`_cap_share`) at the present power share ``p``, and
    ``p*`` one Newton step from ``p`` to the cap's fixed point (:func:`_fixed_point_share`).
    ``c`` is taken at ``p`` and at ``p`` plus :data:`FIXED_POINT_STEP`. Under numpy both are
    one evaluation, the two states stacked on a new leading axis: a small batch's step is
    bound by the calls' overhead, and the sine case behind the kept policy runs 1.2 to 1.4
    times faster so (``benchmarks/guard.py``). The values are those of two evaluations to
    rounding: numpy's vector loops may round a longer array's elements differently. Under
    JAX the two evaluations stay apart; compiled, stacking only copies, and the compiled
    rollout ran 1.5 times slower with it.

    Parameters
    ----------
    guard
        The guard.
    state
        What the followers sense (numpy or JAX arrays).
    margin
        The guard's margin, m.
    resistance
        The resistance the guard's parts share (:func:`guard_resistance`), N: it does not
        depend on the power, so both states take it.
    """
    xp = namespace(state.power_w, state.speed_ms, state.gap_m)
    p_max = guard.vessel.p_max_w
    present = xp.clip(xp.asarray(state.power_w, float) / p_max, 0.0, 1.0)
    above = replace(state, power_w=(present + FIXED_POINT_STEP) * p_max)
    if xp is np:
        both = _stacked_states(state, above)
        share, share_above = _cap_share(
            guard, both, np.asarray(margin, float)[None, ...], resistance
        )
    else:
        share = _cap_share(guard, state, margin, resistance)
        share_above = _cap_share(guard, above, margin, resistance)
    return xp.minimum(share, _fixed_point_share(present, share, share_above))


def _stacked_states(first: FollowerState, second: FollowerState) -> FollowerState:
    """Two numpy follower states as one, on a new leading axis of length 2 (``None`` kept)."""

    def stack(a: Any, b: Any) -> Any:
        if a is None:
            return None
        return np.stack(np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float)))

    return FollowerState(
        *(stack(getattr(first, f.name), getattr(second, f.name)) for f in fields(first))
    )


def _fixed_point_share(
    present: np.ndarray, share: np.ndarray, share_above: np.ndarray
) -> np.ndarray:
    """One Newton step from the present power to the cap's fixed point, a share of ``P_max``.

    The cap's share ``c(p)`` at power share ``p`` falls with ``p`` (the guard gap falls as the
    power it is taken at rises: a longer cut, more gained over it); its fixed point
    ``c(p*) = p*`` is ``p + (c(p) - p) / (1 + g)`` where ``c`` falls at the slope ``g``, here
    taken over :data:`FIXED_POINT_STEP` above ``p``. Within [0, 1].

    Parameters
    ----------
    present
        The present power's share of ``P_max``, ``p``.
    share
        The cap's share of ``P_max`` at the present power, ``c(p)``.
    share_above
        The cap's share at :data:`FIXED_POINT_STEP` above it, ``c(p + step)``.
    """
    xp = namespace(present, share, share_above)
    slope = xp.maximum((share - share_above) / FIXED_POINT_STEP, 0.0)
    return xp.clip(present + (share - present) / (1.0 + slope), 0.0, 1.0)


def coast_guard_hold_w(guard: CoastGuard, state: FollowerState) -> np.ndarray:
    """The floor of the guard's cap that keeps a slow follower from drifting back, W.

    The power (:func:`ais_follow.sim.dynamics.power_for_acceleration`, within ``[0, P_max]``)
    that accelerates the follower by ``(v_hold - v) / guard.hold_time_s``, where the hold
    speed ``v_hold`` (m/s over ground) is ``guard.hold_speed_ms`` or the leader's speed where
    that is lower: the power that holds ``v_hold`` at ``v_hold``, more below it, less above it
    and 0 once the follower is so much faster that coasting slows it by less than asked for.
    Behind a leader holding its speed, a follower held at ``v_hold`` closes no gap.

    Parameters
    ----------
    guard
        The guard (with its hold set).
    state
        What the followers sense (numpy or JAX arrays).
    """
    return _hold_w(guard, state, None)


def _hold_w(guard: CoastGuard, state: FollowerState, resistance_n: Any) -> np.ndarray:
    """:func:`coast_guard_hold_w` with the follower's resistance given.

    ``resistance_n`` is the resistance at the follower's speed through the water, N
    (``None``: evaluated here).
    """
    if guard.hold_speed_ms is None or guard.hold_time_s is None:
        raise ValueError("this coast guard has no hold")
    xp = namespace(state.speed_ms, state.leader_speed_ms)
    speed = xp.asarray(state.speed_ms, float)
    hold = xp.minimum(xp.asarray(state.leader_speed_ms, float), guard.hold_speed_ms)
    wanted = (hold - speed) / guard.hold_time_s
    return dynamics.power_for_acceleration(
        guard.vessel, wanted, speed, state.river, resistance_n=resistance_n
    )


def coast_guard_squat_cap_w(guard: CoastGuard, state: FollowerState) -> np.ndarray:
    """The cap that keeps the follower's squat at most ``guard.max_squat_m``, W.

    The power (:func:`ais_follow.sim.dynamics.power_for_acceleration`, within ``[0, P_max]``)
    that accelerates the follower through the water by ``(v_sq - v_r) / guard.squat_time_s``,
    where ``v_sq`` is the speed through the water whose Barrass squat in the river here is
    ``guard.max_squat_m`` (:func:`ais_follow.sim.dynamics.squat_speed_ms`) and ``v_r`` the
    follower's: the power that holds ``v_sq``, more below it, less above it. The depth below
    keel a river keeps at least (the validation world's 0.3 m) is what ``max_squat_m`` is set
    below: the depth ahead is not known, and a follower whose squat stays under the least
    depth the river keeps does not ground wherever the depth falls to it. A stream that turns
    against the follower raises its speed through the water at once (the speed over ground
    changes only as the engine moves it, and no faster than coasting sheds it), so the cap
    is kept below that depth by a margin, and a fast enough turn still breaks it. With
    ``guard.squat_stream_share``, ``v_r`` is taken with that share of a stream running with
    the follower gone (``v - (1 - share) max(c, 0) - min(c, 0)``, ``c`` the stream along the
    travel): the cap then sheds the speed a weakening stream would add before it weakens.
    With ``guard.squat_stream_fall_ms``, ``v_r`` is taken that much faster besides, whichever
    way the stream runs: a stream that falls by that much at once leaves the follower at the
    squat's speed.

    Parameters
    ----------
    guard
        The guard (with its squat cap set).
    state
        What the followers sense (numpy or JAX arrays).
    """
    return _squat_cap_w(guard, state, None)


def _squat_cap_w(guard: CoastGuard, state: FollowerState, resistance_n: Any) -> np.ndarray:
    """:func:`coast_guard_squat_cap_w` with the follower's resistance given.

    ``resistance_n`` is the resistance at the follower's speed through the water, N
    (``None``: evaluated here).
    """
    if guard.max_squat_m is None or guard.squat_time_s is None:
        raise ValueError("this coast guard has no squat cap")
    vessel = guard.vessel
    xp = namespace(state.speed_ms, state.stream_ms)
    speed = xp.asarray(state.speed_ms, float)
    depth = dynamics.water_depth(vessel, state.depth_below_keel_m)
    limit = dynamics.squat_speed_ms(vessel, guard.max_squat_m, state.cross_section_m2, depth)
    stream = xp.asarray(state.stream_ms, float)
    kept = stream - guard.squat_stream_share * xp.maximum(stream, 0.0)
    wanted = (limit - (speed - kept) - guard.squat_stream_fall_ms) / guard.squat_time_s
    return dynamics.power_for_acceleration(
        vessel, wanted, speed, state.river, resistance_n=resistance_n
    )


def check_leader_filter_step(filter_s: float, dt_s: float) -> None:
    """Raise :class:`ConfigError` if the leader filter is on and shorter than the step.

    The filter (:func:`filtered_leader_accel_ms2`) moves ``dt_s / filter_s`` of the way a
    step; above 1 it overshoots.

    Parameters
    ----------
    filter_s
        The guard's leader filter time constant, s (0: none).
    dt_s
        The action's step, s.
    """
    if 0 < filter_s < dt_s:
        raise ConfigError(
            f"coast_guard_leader_decel_filter_s must be at least the action's dt_s ({dt_s} s),"
            f" got {filter_s}"
        )


def check_rate_limits(limit_w_s: float, cut_limit_w_s: float) -> None:
    """Raise :class:`ConfigError` unless both power-rate bounds are valid.

    The bound is finite and >= 0, and the cut's as :func:`check_cut_rate_limit` asks.

    Parameters
    ----------
    limit_w_s
        Largest change (increase) of the power, W/s (0: none).
    cut_limit_w_s
        Largest decrease, W/s (0: ``limit_w_s``).
    """
    if not (math.isfinite(limit_w_s) and limit_w_s >= 0):
        raise ConfigError(f"power_rate_limit_w_s must be finite and >= 0, got {limit_w_s}")
    check_cut_rate_limit(limit_w_s, cut_limit_w_s)


def check_cut_rate_limit(limit_w_s: float, cut_limit_w_s: float) -> None:
    """Raise :class:`ConfigError` unless the cut's bound is finite, >= 0 and set with a bound.

    Parameters
    ----------
    limit_w_s
        Largest change (increase) of the power, W/s (0: none).
    cut_limit_w_s
        Largest decrease, W/s (0: ``limit_w_s``).
    """
    if not (math.isfinite(cut_limit_w_s) and cut_limit_w_s >= 0):
        raise ConfigError(f"power_cut_rate_limit_w_s must be finite and >= 0, got {cut_limit_w_s}")
    if cut_limit_w_s > 0 and limit_w_s <= 0:
        raise ConfigError(
            "power_cut_rate_limit_w_s needs power_rate_limit_w_s (the bound on the increase) "
            "set too"
        )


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
    xp = namespace(gap_m, depth_below_keel_m, speed_through_water_ms, cross_section_m2)
    depth = dynamics.water_depth(vessel, depth_below_keel_m)
    squat = dynamics.squat(vessel, speed_through_water_ms, cross_section_m2, depth)
    gap = xp.asarray(gap_m, float)
    return SafetyState(
        collision=gap <= 0,
        grounding=xp.asarray(depth_below_keel_m, float) - squat < 0,
        squat_m=squat,
    )


def observation_size(config: EnvConfig) -> int:
    """Number of observations: the study's 7, plus the time gap and coast gap if configured."""
    return ObservationSpec.from_env(config).size


def observation(config: EnvConfig, state: FollowerState) -> np.ndarray:
    """The normalised observations ``(n, observation_size)`` of ``config``, float32.

    See :meth:`ais_follow.sim.observation.ObservationSpec.build`.
    """
    return ObservationSpec.from_env(config).build(state)


class BatchState(NamedTuple):
    """State of a batch of episodes (arrays of one length; a JAX pytree).

    Parameters
    ----------
    speed_ms
        Follower speed over ground, m/s.
    power_w
        Engine power applied in the last step, W.
    gap_m
        Bow-to-stern gap, m.
    follower_position_m, leader_position_m
        Positions along the river since the start, m.
    river
        The AR(1) leader and river processes.
    steps
        Steps taken.
    done
        Whether the episode has ended (terminated or truncated).
    leader_power_w
        Engine power of a powered leader, W (``None`` for the study's AR(1) leader speed;
        :attr:`ais_follow.sim.processes.ProcessConfig.leader_power_share`).
    leader_accel_ms2
        The leader's change of speed in the last step over the step, m/s^2 (``None`` unless
        :attr:`EnvConfig.leader_accel_observation`).
    leader_powered
        Whether each episode's leader is powered (``None`` unless the processes mix both
        kinds of leader: :attr:`ais_follow.sim.processes.ProcessConfig.mixes_leaders`).
    leader_accel_filtered_ms2
        The leader's acceleration through the guard's filter, m/s^2 (``None`` unless
        :attr:`EnvConfig.coast_guard_leader_decel_filter_s`).
    """

    speed_ms: np.ndarray
    power_w: np.ndarray
    gap_m: np.ndarray
    follower_position_m: np.ndarray
    leader_position_m: np.ndarray
    river: ProcessState
    steps: np.ndarray
    done: np.ndarray
    leader_power_w: np.ndarray | None = None
    leader_accel_ms2: np.ndarray | None = None
    leader_powered: np.ndarray | None = None
    leader_accel_filtered_ms2: np.ndarray | None = None


class ResetDraws(NamedTuple):
    """The random numbers of a reset, drawn by the caller (numpy ``Generator`` or JAX keys).

    Parameters
    ----------
    leader_uniform
        ``(n,)`` uniform in [0, 1): the leader's initial speed within ``initial_speed_ms``.
    river_normals
        ``(3, n)`` standard normal: depth below keel, cross-section, stream.
    follower_uniform
        ``(n,)`` uniform in [0, 1): the follower's initial speed.
    """

    leader_uniform: np.ndarray
    river_normals: np.ndarray
    follower_uniform: np.ndarray


def draw_reset(rng: np.random.Generator, n: int) -> ResetDraws:
    """The random numbers of a reset from a numpy ``Generator`` (in the reference order)."""
    leader = rng.random(n)
    river = rng.standard_normal((3, n))
    return ResetDraws(leader, river, rng.random(n))


def draw_step(rng: np.random.Generator, n: int) -> np.ndarray:
    """The random numbers of a step from a numpy ``Generator``: ``(ADVANCE_DRAWS, n)``."""
    return rng.standard_normal((ADVANCE_DRAWS, n))


def river_geometry(state: BatchState) -> dynamics.RiverGeometry:
    """The river the followers of ``state`` are in."""
    return river_geometry_of(state.river)


def river_geometry_of(river: ProcessState) -> dynamics.RiverGeometry:
    """The river of process values ``river``."""
    return dynamics.RiverGeometry(river.depth_below_keel_m, river.cross_section_m2, river.stream_ms)


def reset_batch(config: EnvConfig, draws: ResetDraws) -> BatchState:
    """Start a batch of episodes from the random numbers ``draws`` (pure).

    Leader and follower speeds uniform in ``initial_speed_ms`` (the follower's through the
    water capped at ``max_initial_limit_share`` of its limit speed), river values stationary,
    gap ``initial_gap_m``, power 0.
    """
    xp = namespace(*draws)
    low, high = config.initial_speed_ms
    leader_powered, leader_uniform = _leader_kind(config, xp.asarray(draws.leader_uniform, float))
    leader = low + (high - low) * leader_uniform
    river = initial_state(config.processes, draws.river_normals, leader_speed_ms=leader)
    follower = low + (high - low) * xp.asarray(draws.follower_uniform, float)
    depth = dynamics.water_depth(config.vessel, river.depth_below_keel_m)
    v_lim = dynamics.limit_speed(config.vessel, river.cross_section_m2, depth)
    follower = xp.minimum(follower, config.max_initial_limit_share * v_lim + river.stream_ms)
    zeros = xp.zeros_like(follower)
    leader_power = None
    if config.processes.leader_power_share is not None:
        # a powered leader starts below its limit speed too, at the power that holds it
        leader = xp.minimum(
            river.leader_speed_ms, config.max_initial_limit_share * v_lim + river.stream_ms
        )
        if leader_powered is not None:
            leader = xp.where(leader_powered, leader, river.leader_speed_ms)
        river = river._replace(leader_speed_ms=leader)
        leader_power = _leader_power_clipped(
            config,
            dynamics.power_for_acceleration(config.vessel, zeros, leader, river_geometry_of(river)),
        )
    return BatchState(
        speed_ms=follower,
        power_w=zeros,
        gap_m=zeros + config.initial_gap_m,
        follower_position_m=zeros,
        leader_position_m=zeros + config.initial_gap_m,
        river=river,
        steps=xp.zeros(follower.shape, dtype=xp.int64),
        done=xp.zeros(follower.shape, dtype=bool),
        leader_power_w=leader_power,
        leader_accel_ms2=zeros if config.leader_accel_observation else None,
        leader_powered=leader_powered,
        leader_accel_filtered_ms2=zeros if config.coast_guard_leader_decel_filter_s else None,
    )


def _leader_kind(config: EnvConfig, uniform: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """Each episode's leader kind and the uniform number left for its initial speed.

    Where the processes mix leaders, an episode's leader is powered where ``uniform`` is below
    the powered share ``s``. The number is then rescaled within its part (``u / s`` or
    ``(u - s) / (1 - s)``): uniform in [0, 1) again and independent of the kind. Else the kind
    is ``None`` and ``uniform`` is returned as it is.
    """
    if not config.processes.mixes_leaders:
        return None, uniform
    xp = namespace(uniform)
    share = config.processes.powered_leader_share
    powered = uniform < share
    return powered, xp.where(powered, uniform / share, (uniform - share) / (1.0 - share))


def _leader_power_clipped(config: EnvConfig, power_w: np.ndarray) -> np.ndarray:
    """A powered leader's engine power within its share range, W."""
    xp = namespace(power_w)
    low, high = config.processes.leader_power_share_range
    p_max = config.vessel.p_max_w
    return xp.clip(power_w, low * p_max, high * p_max)


def powered_leader_step(
    config: EnvConfig, state: BatchState, normal: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The engine power (W) and speed over ground (m/s) of a powered leader after a step.

    The power share takes one step of its AR(1) process (innovation ``normal``) within its
    range; the leader, a vessel like the follower, is then integrated one step in the river
    of ``state`` (:func:`ais_follow.sim.dynamics.step`). :func:`step_batch` then keeps it at
    least ``min_leader_speed_through_water_ms`` through the water, as the AR(1) leader is.
    """
    process = config.processes.leader_power_share
    assert process is not None, "the leader is not powered"
    assert state.leader_power_w is not None, "the state has no leader power"
    p_max = config.vessel.p_max_w
    power = _leader_power_clipped(
        config, process.step(state.leader_power_w / p_max, normal) * p_max
    )
    speed, _, _ = dynamics.step(
        config.vessel,
        power,
        state.river.leader_speed_ms,
        state.leader_position_m,
        river_geometry(state),
        config.dt_s,
    )
    return power, speed


def follower_state(state: BatchState) -> FollowerState:
    """What each follower of ``state`` senses."""
    river = state.river
    return FollowerState(
        state.speed_ms,
        state.power_w,
        state.gap_m,
        river.leader_speed_ms,
        river.depth_below_keel_m,
        river.cross_section_m2,
        river.stream_ms,
        state.leader_accel_ms2,
        state.leader_accel_filtered_ms2,
    )


def sensed_after_step(info: dict[str, Any]) -> FollowerState:
    """What the followers sense after a step, from its ``info`` (arrays or scalars).

    ``info`` carries every :class:`FollowerState` field under its own name (the leader's
    filtered acceleration only where the guard filters it).
    """
    xp = namespace(*info.values())
    names = [n for n in FollowerState.__dataclass_fields__ if n in info]
    return FollowerState(**{n: xp.atleast_1d(xp.asarray(info[n], float)) for n in names})


STEP_INFO = (
    "time_gap_s",
    "safety",
    "comfort",
    "reward",
    "gap_m",
    "speed_ms",
    "speed_through_water_ms",
    "leader_speed_ms",
    "leader_accel_ms2",
    "power_w",
    "power_rate_w_s",
    "acceleration_ms2",
    "depth_below_keel_m",
    "cross_section_m2",
    "stream_ms",
    "squat_m",
    "collision",
    "grounding",
    "terminated",
    "truncated",
)
"""The keys of a step's ``info``, in order."""


def rate_limited_power_w(
    power_w: np.ndarray,
    previous_power_w: np.ndarray,
    limit_w_s: float,
    dt_s: float,
    cut_limit_w_s: float = 0.0,
) -> np.ndarray:
    """The engine power after a step whose change is bounded, W.

    Parameters
    ----------
    power_w
        The power asked for, W.
    previous_power_w
        The power in the step before, W.
    limit_w_s
        Largest change, W/s (0: none; ``power_w`` is returned as it is); with
        ``cut_limit_w_s`` set, the largest increase.
    dt_s
        Step, s.
    cut_limit_w_s
        Largest decrease, W/s (0: ``limit_w_s``).

    Returns
    -------
    numpy.ndarray
        ``power_w`` clipped to ``previous_power_w - (cut_limit_w_s or limit_w_s) * dt_s`` ..
        ``previous_power_w + limit_w_s * dt_s`` (numpy or JAX, as the inputs).
    """
    if limit_w_s <= 0:
        return power_w
    xp = namespace(power_w, previous_power_w)
    cut = cut_limit_w_s if cut_limit_w_s > 0 else limit_w_s
    previous = xp.asarray(previous_power_w, float)
    return xp.clip(xp.asarray(power_w, float), previous - cut * dt_s, previous + limit_w_s * dt_s)


def step_batch(
    config: EnvConfig, state: BatchState, action: np.ndarray, normals: np.ndarray
) -> tuple[BatchState, dict[str, np.ndarray]]:
    """Advance every episode one step (pure): the one definition of the environment's step.

    Parameters
    ----------
    config
        The environment.
    state
        The batch now.
    action
        Engine power shares ``P / P_max``, clipped to [0, 1], one per episode (capped by the
        coast guard where ``config.coast_guard``, the power then moves towards it within
        ``config.power_rate_limit_w_s`` and ``config.power_cut_rate_limit_w_s``).
    normals
        Standard normal innovations of the processes ``(ADVANCE_DRAWS, n)``.

    Returns
    -------
    state : BatchState
        The batch after the step.
    info : dict
        Arrays under :data:`STEP_INFO`: the reward and its terms, gap (m), time gap (s),
        speeds (m/s), the leader's and the follower's acceleration (m/s^2), power (W) and
        its change over the step (W/s), the
        river, squat (m), ``collision``, ``grounding``, ``terminated``, ``truncated``.
    """
    xp = namespace(*state.river, action, normals)
    vessel = config.vessel
    a = xp.clip(xp.asarray(action, float).reshape(state.speed_ms.shape), 0.0, 1.0)
    asked = a * vessel.p_max_w
    guard = config.coast_guard_params()
    if guard is not None:
        asked = xp.minimum(asked, coast_guard_cap_w(guard, follower_state(state)))
    power = rate_limited_power_w(
        asked,
        state.power_w,
        config.power_rate_limit_w_s,
        config.dt_s,
        config.power_cut_rate_limit_w_s,
    )
    power_rate = (power - state.power_w) / config.dt_s
    speed, position, accel = dynamics.step(
        vessel, power, state.speed_ms, state.follower_position_m, river_geometry(state), config.dt_s
    )
    river = advance(config.processes, state.river, normals)
    leader_power = state.leader_power_w
    if leader_power is not None:
        leader_power, leader_speed = powered_leader_step(config, state, normals[0])
        floor = river.stream_ms + config.processes.min_leader_speed_through_water_ms
        leader_speed = xp.maximum(leader_speed, floor)
        if state.leader_powered is not None:  # the others keep the study's AR(1) speed
            leader_speed = xp.where(state.leader_powered, leader_speed, river.leader_speed_ms)
        river = river._replace(leader_speed_ms=leader_speed)
    leader_position = (
        state.leader_position_m
        + (state.river.leader_speed_ms + river.leader_speed_ms) * config.dt_s / 2
    )
    gap = (
        state.gap_m
        + (leader_position - state.leader_position_m)
        - (position - state.follower_position_m)
    )
    steps = state.steps + 1
    through_water = speed - river.stream_ms
    terms = config.reward.terms(gap, through_water, power_rate, config.dt_s, vessel.p_max_w)
    safety = safety_state(
        vessel, gap, river.depth_below_keel_m, through_water, river.cross_section_m2
    )
    leader_accel = (river.leader_speed_ms - state.river.leader_speed_ms) / config.dt_s
    filtered = state.leader_accel_filtered_ms2
    if filtered is not None:
        filtered = filtered_leader_accel_ms2(
            filtered, leader_accel, config.dt_s, config.coast_guard_leader_decel_filter_s
        )
    terminated = safety.collision | (safety.grounding & config.terminate_on_grounding)
    truncated = ~terminated & (steps >= config.episode_steps)
    new_state = BatchState(
        speed_ms=speed,
        power_w=power,
        gap_m=gap,
        follower_position_m=position,
        leader_position_m=leader_position,
        river=river,
        steps=steps,
        done=terminated | truncated,
        leader_power_w=leader_power,
        leader_accel_ms2=leader_accel if config.leader_accel_observation else None,
        leader_powered=state.leader_powered,
        leader_accel_filtered_ms2=filtered,
    )
    info = {
        **terms,
        "gap_m": gap,
        "speed_ms": speed,
        "speed_through_water_ms": through_water,
        "leader_speed_ms": river.leader_speed_ms,
        "leader_accel_ms2": leader_accel,
        "power_w": power,
        "power_rate_w_s": power_rate,
        "acceleration_ms2": accel,
        "depth_below_keel_m": river.depth_below_keel_m,
        "cross_section_m2": river.cross_section_m2,
        "stream_ms": river.stream_ms,
        "squat_m": safety.squat_m,
        "collision": safety.collision,
        "grounding": safety.grounding,
        "terminated": terminated,
        "truncated": truncated,
    }
    if filtered is not None:
        info["leader_accel_filtered_ms2"] = filtered
    return new_state, info


class FollowingSimulator:
    """``n`` independent vessel-following episodes in the AR(1) training world (numpy).

    A stateful view of :func:`reset_batch` and :func:`step_batch` drawing its random numbers
    from a numpy ``Generator``; :mod:`ais_follow.sim.jax_backend` runs the same functions
    jitted.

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

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """Start every episode; return the observations ``(n, spec.size)``."""
        self.state = reset_batch(self.config, draw_reset(rng, self.n))
        return self.observe()

    def follower_state(self) -> FollowerState:
        """What each follower senses now."""
        assert self.state is not None, "call reset() first"
        return follower_state(self.state)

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
            Arrays under :data:`STEP_INFO` (see :func:`step_batch`).
        """
        assert self.state is not None, "call reset() first"
        self.state, info = step_batch(self.config, self.state, action, draw_step(rng, self.n))
        return self.observe(), info
