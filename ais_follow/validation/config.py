"""Settings of ``aisfollow validate``: which scenarios and controllers, how many episodes."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ais_follow.budget import check_size
from ais_follow.errors import ConfigError

SCENARIOS = ("ar1", "sine", "rhine", "platoon", "replay")
"""The study's validation scenarios, and the replay of a recorded pair."""
CONTROLLERS = ("rl", "idm", "idm_bounded", "guard")
"""The controllers validate can run: the trained policy, the IDM baseline, the IDM under the
policy's power-rate bound (:func:`ais_follow.validation.controllers.bounded_idm`), and the
policy's coast guard behind full power asked
(:func:`ais_follow.validation.controllers.guard_alone`)."""
POLICY_CONTROLLERS = ("rl", "idm_bounded", "guard")
"""The controllers that need a policy: the actor, its power-rate bound or its guard."""
DEFAULT_CONTROLLERS = ("rl", "idm")
"""The controllers validate runs unless told."""


VARIANT_SCENARIOS = ("sine", "rhine", "platoon")
"""The scenarios ``--variants`` draws randomised variants of."""


def _check_range(name: str, value: tuple[float, float], low: float = -math.inf) -> None:
    if not (
        len(value) == 2 and all(math.isfinite(v) for v in value) and low <= value[0] <= value[1]
    ):
        raise ConfigError(f"{name} must be a finite range (low, high) above {low}, got {value}")


EPISODE_BYTES = 501 * 30 * 8
"""Memory per AR(1) episode (501 steps of about 30 series), bytes."""


@dataclass(frozen=True)
class VariantConfig:
    """How ``aisfollow validate --variants`` randomises sine, rhine and platoon.

    Every range is ``(low, high)``, drawn uniformly unless said otherwise. Speeds are through
    the water; a vessel's start speed over ground adds the stream where it starts.

    Parameters
    ----------
    upstream_share
        Share of variants that travel upstream (against the stream).
    wavelength_factor
        Sine river: each wavelength (depth, cross-section, stream) times a factor drawn
        log-uniformly from this range; each phase uniform in [0, 2 pi).
    stream_mean_ms
        Sine river: mean stream, m/s (0: still water); the amplitude scales with it as in
        the default river (0.5 m/s at 1.2 m/s).
    leader_speed_ms
        Sine: the leader's speed levels after its 2 m/s start, m/s.
    schedule_shift_s
        Sine: each level change moved by up to this much either way, s.
    ramp_s
        Sine: duration of the leader's speed ramps, s.
    leader_power_w
        Rhine and platoon: the leader's engine power levels, W.
    drop_power_w
        Platoon downstream: the leader's power during the drop, W (the study's 0.02 MW at
        the low end).
    upstream_drop_power_w
        Platoon upstream: the same, W; against the stream a leader below about 0.16 MW
        falls under 2 m/s through the water within the drop.
    drop_time_s
        Platoon: when the drop starts, s (it lasts ``drop_duration_s``).
    drop_duration_s
        Platoon: how long the drop lasts, s.
    start_km_share
        Rhine and platoon: the start kilometre is drawn in this first share of the profile,
        seen in the direction of travel.
    offset_m
        Rhine: leader and follower lateral offsets, drawn apart; platoon: one offset for
        the whole string, m.
    start_speed_ms
        Start speeds through the water, m/s (the sine leader starts at 2 m/s).
    initial_gap_m
        Sine and rhine: bow-to-stern gap at the start, m.
    platoon_gap_m
        Platoon: gap between neighbours at the start, m.
    min_leader_speed_ms
        A variant is excluded where its leader's speed through the water falls below this,
        m/s (the study's floor of the leader process).
    exclude_unavoidable_collisions
        Also exclude a draw whose first follower collides with its leader even at zero power
        from the start: no controller avoids that collision (a follower's position at every
        time grows with its power), so such a draw measures the start, not the controller
        (a follower drawn 441 m behind at 3.7 m/s through the water, its leader at 2 m/s).
    max_excluded_share
        Above this share of excluded draws the variants are an error (their ranges are
        wrong for the river).
    """

    upstream_share: float = 0.5
    wavelength_factor: tuple[float, float] = (0.5, 2.0)
    stream_mean_ms: tuple[float, float] = (0.0, 1.5)
    leader_speed_ms: tuple[float, float] = (2.0, 4.5)
    schedule_shift_s: float = 400.0
    ramp_s: tuple[float, float] = (150.0, 600.0)
    leader_power_w: tuple[float, float] = (0.3e6, 0.8e6)
    drop_power_w: tuple[float, float] = (0.02e6, 0.2e6)
    upstream_drop_power_w: tuple[float, float] = (0.17e6, 0.3e6)
    drop_time_s: tuple[float, float] = (2200.0, 3200.0)
    drop_duration_s: float = 800.0
    start_km_share: float = 0.25
    offset_m: tuple[float, float] = (-40.0, 40.0)
    start_speed_ms: tuple[float, float] = (2.0, 4.5)
    initial_gap_m: tuple[float, float] = (400.0, 1000.0)
    platoon_gap_m: tuple[float, float] = (200.0, 400.0)
    min_leader_speed_ms: float = 2.0
    exclude_unavoidable_collisions: bool = True
    max_excluded_share: float = 0.1

    def __post_init__(self) -> None:
        for name in ("upstream_share", "start_km_share", "max_excluded_share"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {value}")
        _check_range("wavelength_factor", self.wavelength_factor, 1e-3)
        _check_range("stream_mean_ms", self.stream_mean_ms, 0.0)
        _check_range("leader_speed_ms", self.leader_speed_ms, 0.0)
        _check_range("ramp_s", self.ramp_s, 1.0)
        _check_range("leader_power_w", self.leader_power_w, 0.0)
        _check_range("drop_power_w", self.drop_power_w, 0.0)
        _check_range("upstream_drop_power_w", self.upstream_drop_power_w, 0.0)
        _check_range("drop_time_s", self.drop_time_s, 0.0)
        _check_range("offset_m", self.offset_m)
        _check_range("start_speed_ms", self.start_speed_ms, 0.0)
        _check_range("initial_gap_m", self.initial_gap_m, 1.0)
        _check_range("platoon_gap_m", self.platoon_gap_m, 1.0)
        for name in ("schedule_shift_s", "drop_duration_s", "min_leader_speed_ms"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be finite and non-negative, got {value}")


MAX_VARIANTS = 10_000
"""Most variants per scenario one run draws (each holds its whole time series in memory)."""


@dataclass(frozen=True)
class SafetyFilterParams:
    """The stopping-distance rule of :class:`~ais_follow.validation.controllers.SafetyFilter`.

    Parameters
    ----------
    min_gap_m
        Predicted minimum gap below which the engine power is forced to zero, m.
    band_m
        Above ``min_gap_m``, the band in which the allowed power rises linearly from 0 to
        ``P_max``, m.
    horizon_s
        How far ahead the minimum gap is predicted, s. Two coasting vessels converge slowly
        (5 and 3 m/s: 290 m closed in 300 s, 400 m in 600 s, 490 m in 1200 s), so this is a
        horizon, not the whole worst case.
    step_s
        Integration step of the prediction, s (10 s, against 1 s steps over 300 s in the
        tests' cases: at most 15 m less safe, up to 70 m safer near the limit speed).
    control_step_s
        Time between two calls, s (the leader's deceleration is estimated from its speed
        change between calls).
    leader_floor_ms
        Speed through the water the predicted leader does not brake below, m/s (the
        study's floor of the leader process; validation excludes variants that go below).
    """

    min_gap_m: float = 150.0
    band_m: float = 150.0
    horizon_s: float = 300.0
    step_s: float = 10.0
    control_step_s: float = 1.0
    leader_floor_ms: float = 2.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_gap_m) and self.min_gap_m >= 0):
            raise ConfigError(f"min_gap_m must be finite and non-negative, got {self.min_gap_m}")
        for name in ("band_m", "horizon_s", "step_s", "control_step_s", "leader_floor_ms"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be finite and positive, got {value}")
        if self.step_s > self.horizon_s:
            raise ConfigError(f"step_s {self.step_s} exceeds horizon_s {self.horizon_s}")


@dataclass(frozen=True)
class ValidateConfig:
    """Settings of a validation run.

    Parameters
    ----------
    scenarios
        Some of :data:`SCENARIOS`.
    controllers
        Some of :data:`CONTROLLERS`.
    episodes
        Monte-Carlo AR(1) episodes.
    seed
        Seed of the AR(1) episodes.
    replay_event
        Event of the events file to replay (``None``: the longest with time gaps throughout).
    beta
        Comfort weight of the reward the runs are scored with (``None``: the policy's own
        training reward's).
    variants
        Drawn variants of each of sine, rhine and platoon (0: the study's cases only).
    safety_filter
        Also run each controller behind the stopping-distance filter
        (:class:`ais_follow.validation.controllers.SafetyFilter`), as ``<name>+filter``.
    filter_rule
        The filter's rule (:class:`SafetyFilterParams`: margin, band, horizon, steps, the
        leader's floor; in TOML a ``[filter_rule]`` table). Used with ``safety_filter`` only.
    variant_ranges
        What the variants draw from (:class:`VariantConfig`; in TOML a ``[variant_ranges]``
        table).
    idm_time_gap_s
        The IDM baselines' desired time gap on the speed through the water, s (``None``: the
        mode of the scoring reward's lognormal).
    idm_desired_speed_ms
        The IDM baselines' desired speed through the water, m/s (``None``: that of
        :class:`ais_follow.validation.controllers.IDMParams`). Under the policy's comfort
        bound the IDM's reward depends on it and on the time gap (docs/train.md, "The IDM's
        law in the actor's place"); a report run with either set compares against a
        different baseline than the Done-when's, and ``aisfollow targets`` says so.
    profile
        River profile of rhine, platoon and replay (a CSV or Parquet path; ``None``: the
        bundled Middle Rhine).
    km_falls_downstream
        The profile's kilometres fall downstream (the Danube); ``False``: they grow.
    events
        Events file (extract's samples) of the replay (a path; ``None``: the bundled
        synthetic day's).
    """

    scenarios: tuple[str, ...] = SCENARIOS
    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS
    episodes: int = 500
    seed: int = 2_000_000
    replay_event: int | None = None
    beta: float | None = None
    variants: int = 0
    safety_filter: bool = False
    filter_rule: SafetyFilterParams = field(default_factory=SafetyFilterParams)
    variant_ranges: VariantConfig = field(default_factory=VariantConfig)
    idm_time_gap_s: float | None = None
    idm_desired_speed_ms: float | None = None
    profile: str | None = None
    km_falls_downstream: bool = False
    events: str | None = None

    def __post_init__(self) -> None:
        for name in ("profile", "events"):
            value = getattr(self, name)
            if value is not None and not str(value).strip():
                raise ConfigError(f"{name} must be a path to a table, got an empty one")
        for name in ("idm_time_gap_s", "idm_desired_speed_ms"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be finite and positive, got {value}")
        unknown = sorted(set(self.scenarios) - set(SCENARIOS))
        if unknown or not self.scenarios:
            raise ConfigError(f"scenarios must be some of {list(SCENARIOS)}, got {unknown or []}")
        unknown = sorted(set(self.controllers) - set(CONTROLLERS))
        if unknown or not self.controllers:
            raise ConfigError(
                f"controllers must be some of {list(CONTROLLERS)}, got {unknown or []}"
            )
        if self.episodes < 1:
            raise ConfigError(f"episodes must be at least 1, got {self.episodes}")
        check_size("episodes", self.episodes, self.episodes * EPISODE_BYTES)
        if not 0 <= self.variants <= MAX_VARIANTS:
            raise ConfigError(f"variants must be in [0, {MAX_VARIANTS}], got {self.variants}")
        if self.beta is not None and not self.beta >= 0:
            raise ConfigError(f"beta must be non-negative, got {self.beta}")


SELECTION_SEED = 3_000_000
"""Seed of the selection suite's AR(1) episodes and variant draws (the report's is 2 000 000)."""


RANKINGS = ("worst_min_gap", "pass_chance")
"""The rules ``select`` ranks by (:attr:`SelectionConfig.rank_by`)."""


@dataclass(frozen=True)
class SelectionConfig:
    """The selection suite and its ranking.

    Parameters
    ----------
    seed
        Seed of the AR(1) episodes and the variant draws; must differ from the seed the
        chosen policy is reported at.
    episodes
        AR(1) episodes.
    variants
        Drawn variants of each of sine, rhine and platoon.
    gap_floor_m
        Minimum gaps at or above this count as equal in the ranking, m.
    max_rms_power_rate_w_s
        Comfort limit: a policy whose largest RMS power rate over the suite exceeds it (W/s)
        ranks after those within it at the same gap band.
    min_reward_share
        A policy follows only if its AR(1) study reward is at least this share of the IDM's
        on the same episodes; one that does not (a policy that hangs back or drifts with
        the stream at near-zero power is never unsafe) ranks after every one that does.
    replays_per_direction
        Recorded pairs replayed, up to this many upstream and as many downstream: the
        longest events of the events file with time gaps throughout (0: no replay).
    min_speed_over_ground_ms
        A policy follows only if no follower of any run of the suite outside the AR(1)
        episodes (the cases, variants and replays) falls below this speed over ground, m/s
        (0: one that drifts backwards with the stream has given up, which a gap or comfort
        figure does not show). Not the AR(1) episodes: the AR(1) world's stream outruns the
        vessel at full power in some of them (1 of the 200 at the selection seed, 13 of
        2 000), where every controller drifts back; one that gives up in AR(1) fails the
        reward share instead.
    max_settled_gap_m
        A policy follows only if the default sine and Rhine cases settle at most this far
        behind their leader, m: one that hangs back kilometres where the river lets it is
        safe by giving up following, which the gap figures reward (the study's follower
        settles near 140 m in the sine river; the IDM at about 340 m there, 520 m on the
        Rhine).
    rank_by
        ``worst_min_gap`` (the issue's rule): after the policies that do not follow, the
        fewest unsafe runs, then the worst-case minimum gap (banded at ``gap_floor_m``),
        comfort and reward. ``pass_chance``: the fewest unsafe runs outside the AR(1)
        episodes (the cases, variants and replays, each of which the Done-when checks once),
        then the highest chance that a fresh set of AR(1) batches passes the AR(1) targets
        together (``chance_ar1_all``, from the suite's AR(1) episodes; needs at least one
        set of them), then the same gap band, comfort and reward.
    """

    seed: int = SELECTION_SEED
    episodes: int = 200
    variants: int = 20
    gap_floor_m: float = 150.0
    max_rms_power_rate_w_s: float = 10_000.0
    min_reward_share: float = 0.75
    replays_per_direction: int = 2
    min_speed_over_ground_ms: float = 0.0
    max_settled_gap_m: float = 1000.0
    rank_by: str = "worst_min_gap"

    def __post_init__(self) -> None:
        if self.rank_by not in RANKINGS:
            raise ConfigError(f"rank_by must be one of {', '.join(RANKINGS)}, got {self.rank_by!r}")
        if self.episodes < 1 or self.variants < 0 or self.replays_per_direction < 0:
            raise ConfigError(
                "episodes must be at least 1, variants and replays_per_direction at least 0"
            )
        if not math.isfinite(self.min_speed_over_ground_ms):
            raise ConfigError("min_speed_over_ground_ms must be finite")
        if self.seed == ValidateConfig.seed:
            raise ConfigError(
                f"the selection seed must not be validate's default report seed {self.seed}: "
                "a policy chosen on the episodes it is reported on is not judged on unseen ones"
            )
        for name in ("gap_floor_m", "max_rms_power_rate_w_s", "max_settled_gap_m"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ConfigError(f"{name} must be finite and positive")
        if not 0.0 <= self.min_reward_share <= 10.0:
            raise ConfigError(f"min_reward_share must be in [0, 10], got {self.min_reward_share}")


@dataclass(frozen=True)
class ChanceConfig:
    """How the chance of passing the AR(1) targets is estimated.

    Parameters
    ----------
    draws
        Sets of batches drawn for the estimates.
    resamples
        Bootstrap resamples of the episodes, for the intervals of the reward target and of the
        targets together (0: none, those intervals NaN).
    resample_draws
        Sets drawn in each bootstrap resample.
    level
        Level of the intervals (two-sided).
    seed
        Seed of the draws (not of the episodes: those come from the reports).
    """

    draws: int = 4000
    resamples: int = 200
    resample_draws: int = 500
    level: float = 0.95
    seed: int = 0

    def __post_init__(self) -> None:
        if self.draws < 1:
            raise ConfigError(f"draws must be at least 1, got {self.draws}")
        if self.resamples < 0:
            raise ConfigError(f"resamples must be >= 0, got {self.resamples}")
        if self.resample_draws < 1:
            raise ConfigError(f"resample_draws must be at least 1, got {self.resample_draws}")
        if not 0 < self.level < 1:
            raise ConfigError(f"level must be in (0, 1), got {self.level}")
        if self.seed < 0:
            raise ConfigError(f"seed must be >= 0, got {self.seed}")
