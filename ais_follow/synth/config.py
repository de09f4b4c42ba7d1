"""Settings of the synthetic test bed: traffic, AIS realism and outputs."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from datetime import UTC, datetime

from ais_follow.errors import ConfigError
from ais_follow.reward.function import STUDY_MU, STUDY_SIGMA

FORMATS = ("parquet", "csv", "nmea")
"""AIS file formats synth can write."""


MAX_HOURS = 744.0
"""Longest synthetic span, h (31 days; a day of traffic is about 2 M reports)."""


@dataclass(frozen=True)
class TrafficConfig:
    """Settings of the traffic model.

    Parameters
    ----------
    hours
        Simulated time span (vessels enter during it), h.
    vessels_per_day
        Mean number of vessels entering per 24 h (both directions).
    mu, sigma
        Lognormal parameters of the desired time gap (mean and standard deviation of ln T,
        T in s).
    seed
        Seed of every random draw (the traffic is deterministic for a seed).
    dt_s
        Simulation step, s.
    warmup_hours
        Traffic simulated before the recorded span so the river is not empty at its start, h.
    lane_offset_m
        Lateral offset of the downstream lane (the upstream lane is at its negative), m.
    lane_scatter_m
        Standard deviation of each vessel's own lane offset around the lane, m.
    following_tau_s
        Time constant of closing the gap error when following, s.
    overtake_share
        Share of vessels that overtake a slower leader where the river is wide enough.
    overtake_min_width_m
        Smallest river width where overtaking happens, m.
    convoy_share, small_craft_share
        Shares of push convoys and of small craft (Class B) in the fleet.
    """

    hours: float = 24.0
    vessels_per_day: float = 250.0
    mu: float = STUDY_MU
    sigma: float = STUDY_SIGMA
    seed: int = 0
    dt_s: float = 2.0
    warmup_hours: float = 3.0
    lane_offset_m: float = -45.0
    lane_scatter_m: float = 10.0
    following_tau_s: float = 150.0
    overtake_share: float = 0.3
    overtake_min_width_m: float = 280.0
    convoy_share: float = 0.05
    small_craft_share: float = 0.08

    def __post_init__(self) -> None:
        if not 0 < self.hours <= MAX_HOURS:
            raise ConfigError(f"hours must be in (0, {MAX_HOURS}] (31 days), got {self.hours}")
        if not self.vessels_per_day > 0:
            raise ConfigError(f"vessels per day must be positive, got {self.vessels_per_day}")
        if not self.sigma > 0:
            raise ConfigError(f"sigma must be positive, got {self.sigma}")
        if not 0 < self.dt_s <= 5:
            raise ConfigError(f"dt_s must be in (0, 5] s, got {self.dt_s}")


CLASS_A_INTERVALS_S: tuple[tuple[float, float], ...] = (
    (0.0, 10.0),
    (1.5, 6.0),
    (3.5, 3.0),
    (5.5, 2.0),
)
"""Class A report interval by speed over ground: (from speed, m/s; interval, s)."""


@dataclass(frozen=True)
class AisRealism:
    """How the AIS differs from the truth. The defaults are the rates of real inland AIS.

    Parameters
    ----------
    class_a_intervals_s
        Class A report interval by speed over ground: pairs (from speed, m/s; interval, s),
        increasing speeds (default 10 s below 1.5 m/s, 6 s, 3 s, 2 s from 5.5 m/s), each
        interval jittered by +-10 %.
    class_b_interval_s
        Class B report interval, s.
    gps_noise_m
        Standard deviation of the white position noise per axis, m.
    gps_bias_m, gps_bias_tau_s
        Standard deviation per axis (m) and correlation time (s) of each vessel's slowly
        varying position error (an Ornstein-Uhlenbeck process: multipath, satellite
        geometry), on top of the white noise.
    sog_noise_ms, cog_noise_deg, heading_noise_deg
        Noise of speed (m/s), course and heading (deg) before rounding.
    drop_share
        Share of reports lost at random.
    outages_per_vessel_day
        Mean number of AIS outages per vessel and 24 h of its time on the river.
    outage_s
        Range of outage durations, s (drawn uniformly).
    no_dimensions_share
        Share of vessels that send no dimensions (length, beam, A/B/C/D not available).
    antenna_aft_share
        Share of vessels whose GPS antenna lies aft of midships (55 to 92 % of the length
        from the bow, the wheelhouse); the others anywhere from 10 to 90 %.
    duplicate_share, out_of_order_share
        Shares of reports received twice, and of reports swapped with their neighbour.
    sentinel_share
        Share of reports with 'not available' SOG (and, as often, heading 511 and lat 91).
    """

    class_a_intervals_s: tuple[tuple[float, float], ...] = CLASS_A_INTERVALS_S
    class_b_interval_s: float = 30.0
    gps_noise_m: float = 3.0
    gps_bias_m: float = 2.5
    gps_bias_tau_s: float = 120.0
    sog_noise_ms: float = 0.03
    cog_noise_deg: float = 1.5
    heading_noise_deg: float = 1.0
    drop_share: float = 0.05
    outages_per_vessel_day: float = 0.5
    outage_s: tuple[float, float] = (300.0, 900.0)
    no_dimensions_share: float = 0.015
    antenna_aft_share: float = 0.8
    duplicate_share: float = 0.005
    out_of_order_share: float = 0.005
    sentinel_share: float = 0.002

    def __post_init__(self) -> None:
        speeds = [pair[0] for pair in self.class_a_intervals_s]
        intervals = [pair[1] for pair in self.class_a_intervals_s]
        if not speeds or speeds[0] != 0 or any(b <= a for a, b in itertools.pairwise(speeds)):
            raise ConfigError(
                "class_a_intervals_s must start at speed 0 and increase, got "
                f"{list(self.class_a_intervals_s)}"
            )
        if not all(v > 0 for v in intervals) or not self.class_b_interval_s > 0:
            raise ConfigError("report intervals must be positive")
        shares = {
            "drop_share": self.drop_share,
            "no_dimensions_share": self.no_dimensions_share,
            "antenna_aft_share": self.antenna_aft_share,
            "duplicate_share": self.duplicate_share,
            "out_of_order_share": self.out_of_order_share,
            "sentinel_share": self.sentinel_share,
        }
        for name, value in shares.items():
            if not 0 <= value <= 1:
                raise ConfigError(f"{name} must be in [0, 1], got {value}")
        low, high = self.outage_s
        if not 0 < low <= high:
            raise ConfigError(f"outage_s must be (low, high) with 0 < low <= high, got {low, high}")
        others = {
            "gps_noise_m": self.gps_noise_m,
            "gps_bias_m": self.gps_bias_m,
            "outages_per_vessel_day": self.outages_per_vessel_day,
        }
        for name, value in others.items():
            if not 0 <= value < float("inf"):
                raise ConfigError(f"{name} must be finite and non-negative, got {value}")
        if not self.gps_bias_tau_s > 0:
            raise ConfigError(f"gps_bias_tau_s must be positive, got {self.gps_bias_tau_s}")


@dataclass(frozen=True)
class SynthConfig:
    """Settings of a synthetic data set.

    Parameters
    ----------
    traffic
        The traffic model.
    realism
        The AIS defects.
    start
        UTC time of the start of the recorded span.
    formats
        Which AIS files to write (``parquet``, ``csv``, ``nmea``).
    """

    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    realism: AisRealism = field(default_factory=AisRealism)
    start: datetime = datetime(2024, 5, 1, tzinfo=UTC)
    formats: tuple[str, ...] = ("parquet",)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.formats) - set(FORMATS))
        if unknown or not self.formats:
            raise ConfigError(f"formats must be some of {FORMATS}, got {list(self.formats)}")
