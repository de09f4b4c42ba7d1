"""Settings of event extraction: the study's following criteria and our detection choices."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from ais_follow.errors import ConfigError

WINDOW_HOURS = 6.0
"""Default length of the time windows extraction works in, h (both engines; the results do
not depend on it, the memory does: see :mod:`ais_follow.events.windows`)."""

UNCERTAIN_LEADERS = ("drop", "keep")
"""Choices of :attr:`ExtractConfig.uncertain_leaders`."""


@dataclass(frozen=True)
class ExtractConfig:
    """Settings of event extraction.

    Parameters
    ----------
    grid_s
        Common time grid step, s.
    max_interp_gap_s
        Largest report gap across which a vessel is *measured*, s. This is the one
        definition of a **long report gap** (see :func:`ais_follow.events.gaps.classify_gaps`):
        inside a longer gap the vessel is neither a follower nor a certain leader.
    max_obstacle_gap_s
        Largest long report gap across which the vessel's position is still interpolated as
        an *obstacle* for the leader search, s: the vessel behind it is then never paired
        with the one beyond. Inside longer gaps (or with ``0``) the vessel is absent and the
        grid steps there are counted as ``skipped_grid_steps``.
    max_speed_diff_ms
        Following requires ``|v_follower - v_leader|`` below this, m/s (speeds over ground
        along the axis).
    max_gap_m
        Largest bow-to-stern gap of a following sample, m.
    min_speed_through_water_ms
        The time gap is computed only where the follower's speed through the water exceeds
        this, m/s.
    min_axis_speed_ms
        Below this speed along the axis a vessel has no direction of travel (moored,
        turning), m/s.
    direction_window_s
        Width of the centred window over which the chainage trend, the speed along the axis
        and the lateral offset are taken, s.
    max_offset_m
        Positions farther than this from the axis are not on the river section, m.
    from_km, to_km
        Keep samples whose follower is within this kilometre range (``None``: open).
    start, end
        Keep samples in ``[start, end)`` (UTC; ``None``: open).
    lookahead
        How many vessels ahead (in progress order) are checked for lateral overlap.
    assumed_length_m, assumed_beam_m
        Hull assumed for a vessel that sends no length (no beam), m, where its AIS ship type
        does not say more (:data:`ais_follow.events.hulls.SHIP_TYPE_HULLS_M`): a typical
        Rhine motor cargo vessel (CEMT class Va). Such a vessel stays in the leader search as
        an obstacle; samples that would follow it are counted as ``leader_hull_assumed``.
    uncertain_leaders
        What to do with a sample that meets the following criteria behind a leader that
        cannot be measured (inside a long report gap, or with an assumed hull): ``keep``
        (default: kept, with the gap to the interpolated or assumed hull, flagged in the
        sample columns ``leader_in_report_gap`` / ``leader_hull_assumed`` and counted under
        ``flagged``) or ``drop`` (counted under ``dropped`` with those reasons and left
        out). Either way the follower is paired with the right vessel, never the one
        beyond. ``keep`` found 2.3 % more of the true samples on the synthetic test bed at
        the same precision and fit (``docs/extract.md``).
    event_bridge_s
        Hysteresis of events, s: two following samples of one pair at most this far apart
        belong to one event when the follower follows no other vessel in between (a dropout
        of the per-sample criteria, e.g. lateral overlap flickering under GPS noise, does
        not split a following episode). ``grid_s`` bridges nothing (every missing step
        splits).
    off_axis_warn_share, off_axis_error_share
        Share of grid positions off the axis (beyond its ends or farther than
        ``max_offset_m``) above which extraction warns, and above which it stops with an error
        (the tracks are not on this axis: lat/lon swapped, a wrong CRS, another river).
    """

    grid_s: float = 10.0
    max_interp_gap_s: float = 60.0
    max_obstacle_gap_s: float = 900.0
    max_speed_diff_ms: float = 0.2
    max_gap_m: float = 3000.0
    min_speed_through_water_ms: float = 0.5
    min_axis_speed_ms: float = 0.3
    direction_window_s: float = 60.0
    max_offset_m: float = 600.0
    from_km: float | None = None
    to_km: float | None = None
    start: datetime | None = None
    end: datetime | None = None
    lookahead: int = 8
    assumed_length_m: float = 110.0
    assumed_beam_m: float = 11.4
    uncertain_leaders: str = "keep"
    event_bridge_s: float = 300.0
    off_axis_warn_share: float = 0.5
    off_axis_error_share: float = 0.99

    def __post_init__(self) -> None:
        positive = {
            "grid_s": self.grid_s,
            "max_interp_gap_s": self.max_interp_gap_s,
            "max_speed_diff_ms": self.max_speed_diff_ms,
            "max_gap_m": self.max_gap_m,
            "direction_window_s": self.direction_window_s,
            "max_offset_m": self.max_offset_m,
            "assumed_length_m": self.assumed_length_m,
            "assumed_beam_m": self.assumed_beam_m,
        }
        for name, value in positive.items():
            if not value > 0:
                raise ConfigError(f"{name} must be positive, got {value}")
        if self.grid_s > self.max_interp_gap_s:
            raise ConfigError(
                f"grid_s ({self.grid_s}) must not exceed max_interp_gap_s "
                f"({self.max_interp_gap_s}): a grid coarser than the longest gap bridged "
                "would skip whole tracks"
            )
        if not 0 <= self.max_obstacle_gap_s < float("inf"):
            raise ConfigError(
                f"max_obstacle_gap_s must be finite and non-negative, got {self.max_obstacle_gap_s}"
            )
        if not self.grid_s <= self.event_bridge_s < float("inf"):
            raise ConfigError(
                f"event_bridge_s must be at least grid_s ({self.grid_s}) and finite, got "
                f"{self.event_bridge_s}"
            )
        if not 0 < self.off_axis_warn_share <= self.off_axis_error_share <= 1:
            raise ConfigError(
                "need 0 < off_axis_warn_share <= off_axis_error_share <= 1, got "
                f"{self.off_axis_warn_share} and {self.off_axis_error_share}"
            )
        if self.uncertain_leaders not in UNCERTAIN_LEADERS:
            raise ConfigError(
                f"uncertain_leaders must be one of {list(UNCERTAIN_LEADERS)}, got "
                f"{self.uncertain_leaders!r}"
            )
        if self.lookahead < 1:
            raise ConfigError(f"lookahead must be at least 1, got {self.lookahead}")
        if self.from_km is not None and self.to_km is not None and self.from_km >= self.to_km:
            raise ConfigError(f"empty km range: from {self.from_km} to {self.to_km}")
        if self.start is not None and self.end is not None and self.start >= self.end:
            raise ConfigError(f"empty time window: {self.start} to {self.end}")
