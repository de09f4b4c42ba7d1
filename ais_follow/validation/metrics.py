"""Safety, comfort, efficiency and string-stability metrics of follower trajectories.

Pure functions of arrays (one follower's time series), so each can be checked on hand-made
trajectories with known values.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from ais_follow.reward.function import RewardConfig
from ais_follow.sim import dynamics
from ais_follow.sim.simulator import safety_state


def rate(values: np.ndarray, dt_s: float) -> np.ndarray:
    """Backward difference per second (first element: 0), in the unit of ``values`` per s."""
    v = np.asarray(values, float)
    return np.r_[0.0, np.diff(v)] / dt_s


def central_interval(mu: float, sigma: float, share: float = 0.8) -> tuple[float, float]:
    """The central ``share`` of the lognormal time-gap distribution, s."""
    tail = (1.0 - share) / 2.0
    dist = stats.lognorm(s=sigma, scale=math.exp(mu))
    return float(dist.ppf(tail)), float(dist.ppf(1.0 - tail))


@dataclass(frozen=True)
class FollowerMetrics:
    """Metrics of one follower run (units in the names)."""

    collided: bool
    grounded: bool
    min_gap_m: float
    min_time_gap_s: float
    mean_time_gap_s: float
    share_time_gap_in_central_80: float
    rms_power_rate_w_s: float
    max_power_rate_w_s: float
    max_accel_ms2: float
    max_decel_ms2: float
    rms_jerk_ms3: float
    mean_reward: float
    settled_gap_m: float
    min_speed_ms: float


def follower_metrics(
    gap_m: np.ndarray,
    time_gap_s: np.ndarray,
    speed_ms: np.ndarray,
    power_w: np.ndarray,
    reward: np.ndarray,
    collided: np.ndarray,
    grounded: np.ndarray,
    dt_s: float,
    mu: float,
    sigma: float,
    starts_at_initial_power: bool = False,
    settle_window_s: float = 1000.0,
) -> FollowerMetrics:
    """Metrics of one follower's time series (equal-length arrays, step ``dt_s`` s).

    ``max_decel_ms2`` is reported as a positive number; jerk is the rate of the acceleration.
    With ``starts_at_initial_power`` the first sample is the start (the study's ``P_0 = 0``,
    not chosen by the controller), and the power rates leave out the first step's change
    from it, as the training evaluation does; without it, the series starts after that step.
    ``settled_gap_m`` is the mean gap over the last ``settle_window_s`` s (the whole run
    where it is shorter); ``min_speed_ms`` the lowest speed over ground, m/s (negative: the
    follower drifted backwards with the stream).
    """
    gap = np.asarray(gap_m, float)
    t_gap = np.asarray(time_gap_s, float)
    valid = np.isfinite(t_gap)
    low, high = central_interval(mu, sigma)
    accel = rate(speed_ms, dt_s)[1:]
    jerk = rate(accel, dt_s)[1:] if len(accel) > 1 else np.zeros(1)
    p_rate = rate(power_w, dt_s)[2 if starts_at_initial_power else 1 :]
    return FollowerMetrics(
        collided=bool(np.asarray(collided, bool).any()),
        grounded=bool(np.asarray(grounded, bool).any()),
        min_gap_m=float(gap.min()),
        min_time_gap_s=float(t_gap[valid].min()) if valid.any() else math.nan,
        mean_time_gap_s=float(t_gap[valid].mean()) if valid.any() else math.nan,
        share_time_gap_in_central_80=float(((t_gap >= low) & (t_gap <= high))[valid].mean())
        if valid.any()
        else 0.0,
        rms_power_rate_w_s=float(np.sqrt(np.mean(p_rate**2))) if len(p_rate) else 0.0,
        max_power_rate_w_s=float(np.abs(p_rate).max()) if len(p_rate) else 0.0,
        max_accel_ms2=float(max(accel.max(), 0.0)) if len(accel) else 0.0,
        max_decel_ms2=float(max(-accel.min(), 0.0)) if len(accel) else 0.0,
        rms_jerk_ms3=float(np.sqrt(np.mean(jerk**2))),
        mean_reward=float(np.mean(reward)),
        settled_gap_m=float(np.mean(gap[-max(round(settle_window_s / dt_s), 1) :])),
        min_speed_ms=float(np.min(np.asarray(speed_ms, float))),
    )


NEAR_GROUNDING_M = 0.05
"""A run whose least under-keel clearance is below this, m, is a near-grounding (some ten
times as many as groundings in the AR(1) validation world, so they compare controllers on
fewer episodes)."""


def under_keel_clearance_m(
    vessel: dynamics.VesselParams,
    depth_below_keel_m: np.ndarray,
    speed_through_water_ms: np.ndarray,
    cross_section_m2: np.ndarray,
) -> np.ndarray:
    """The water under the squatting keel at each step, m.

    The depth below keel at rest (m) minus the Barrass squat at the speed through the water
    (m/s) in the cross-section (m^2): the margin whose sign is the grounding test
    (:func:`ais_follow.sim.simulator.safety_state`), below 0 where the follower grounds.
    """
    depth = np.asarray(depth_below_keel_m, float)
    gap = np.full(depth.shape, np.nan)
    squat = safety_state(vessel, gap, depth, speed_through_water_ms, cross_section_m2).squat_m
    return depth - squat


def min_under_keel_clearance_m(
    vessel: dynamics.VesselParams,
    depth_below_keel_m: np.ndarray,
    speed_through_water_ms: np.ndarray,
    cross_section_m2: np.ndarray,
) -> float:
    """The least water under the squatting keel over one follower's series, m.

    The least :func:`under_keel_clearance_m`. It counts near-groundings, which are far more
    frequent than groundings and so compare guards on fewer episodes.
    """
    clearance = under_keel_clearance_m(
        vessel, depth_below_keel_m, speed_through_water_ms, cross_section_m2
    )
    return float(np.min(clearance))


def scored_reward(
    reward: RewardConfig,
    gap_m: np.ndarray,
    speed_through_water_ms: np.ndarray,
    power_w: np.ndarray,
    dt_s: float,
    p_max_w: float,
    initial_power_w: float | None = None,
) -> np.ndarray:
    """The reward of every step of one follower's series under ``reward``.

    Scores a run with another reward than the one it ran with (the study's, say), from its
    gaps (m), speeds through the water (m/s) and engine powers (W). The power rate of each
    step is its change from the step before; the first step's is from ``initial_power_w``
    (W) where the series starts after the first action (the AR(1) episodes, from the
    study's ``P_0 = 0``), and zero where the series starts at the initial state.
    """
    power = np.asarray(power_w, float)
    before = power[0] if initial_power_w is None else initial_power_w
    rates = np.diff(power, prepend=before) / dt_s
    return reward.terms(gap_m, speed_through_water_ms, rates, dt_s, p_max_w)["reward"]


def string_stability(
    speeds_ms: Sequence[np.ndarray],
    time_s: np.ndarray,
    transient_s: float,
    window_s: tuple[float, float] | None = None,
) -> dict[str, list[float] | bool]:
    """Speed-fluctuation amplification along a platoon.

    Parameters
    ----------
    speeds_ms
        Speed series of the leader (first) and each follower in order, m/s.
    time_s
        Common times, s.
    transient_s
        Samples before this time are left out of the standard deviations (initial approach).
    window_s
        Optional ``(start, end)``, s, around a disturbance (e.g. the leader's power drop) for
        the peak-to-peak ratios.

    Returns
    -------
    dict
        ``std_ratio``: for each follower, std of its speed after the transient over its
        predecessor's; ``ptp_ratio``: the same with peak-to-peak amplitude inside the window;
        ``string_stable``: every ratio at or below 1.
    """
    t = np.asarray(time_s, float)
    after = t >= transient_s
    stds = [float(np.std(np.asarray(v, float)[after])) for v in speeds_ms]
    std_ratio = [
        stds[i] / stds[i - 1] if stds[i - 1] > 0 else math.inf for i in range(1, len(stds))
    ]
    out: dict[str, list[float] | bool] = {"std_ratio": std_ratio}
    ratios = list(std_ratio)
    if window_s is not None:
        inside = (t >= window_s[0]) & (t <= window_s[1])
        ptps = [float(np.ptp(np.asarray(v, float)[inside])) for v in speeds_ms]
        ptp_ratio = [
            ptps[i] / ptps[i - 1] if ptps[i - 1] > 0 else math.inf for i in range(1, len(ptps))
        ]
        out["ptp_ratio"] = ptp_ratio
        ratios += ptp_ratio
    out["string_stable"] = bool(all(r <= 1.0 for r in ratios))
    return out
