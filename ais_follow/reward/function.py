"""The vessel-following reward: a lognormal time-gap density plus a comfort penalty.

Pure functions of arrays (no gymnasium), after the reference study (adapted from Zhu et al.
2020 for car following)::

    r = f_T(T | mu, sigma) - beta * (dt / P_max * dP/dt)^2

with ``T = gap / speed_through_water`` the bow-to-stern time gap (s) and ``f_T`` the lognormal
density (1/s). Where the speed through the water is not positive there is no time gap and the
safety term is zero. The functions compute in the namespace of their inputs (numpy, or
``jax.numpy`` under the jitted simulator; :func:`ais_follow.arrays.namespace`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ais_follow.arrays import namespace
from ais_follow.errors import ConfigError

STUDY_MU = 5.41
"""The study's fitted mean of ln T (Middle Rhine, T in s)."""
STUDY_SIGMA = 1.06
"""The study's fitted standard deviation of ln T."""
STUDY_T_MAX_S = 1000.0
"""Upper end of the time-gap range the study fitted on, s."""
STUDY_BETA = 0.0004
"""The study's comfort weight."""
STUDY_SOURCE = "study defaults (Middle Rhine, 60 km, 24 h)"
FORMULA = "r = f_T(T | mu, sigma) - beta * (dt / P_max * dP/dt)^2, T = gap / v_through_water"


def time_gap_s(gap_m: np.ndarray, speed_through_water_ms: np.ndarray) -> np.ndarray:
    """Bow-to-stern time gap in s; NaN where the speed through the water is not positive.

    Parameters
    ----------
    gap_m
        Bow-to-stern gap, m.
    speed_through_water_ms
        Follower speed through the water, m/s.
    """
    xp = namespace(gap_m, speed_through_water_ms)
    gap = xp.asarray(gap_m, float)
    speed = xp.asarray(speed_through_water_ms, float)
    positive = speed > 0
    return xp.where(positive, gap / xp.where(positive, speed, 1.0), xp.nan)


def lognormal_density(t_s: np.ndarray, mu: float, sigma: float) -> np.ndarray:
    """Lognormal density of the time gap, 1/s; zero for non-positive or missing ``t_s``.

    Parameters
    ----------
    t_s
        Time gap, s.
    mu, sigma
        Mean and standard deviation of ln T (scipy: ``lognorm(s=sigma, scale=exp(mu))``).
    """
    xp = namespace(t_s)
    t = xp.asarray(t_s, float)
    valid = xp.isfinite(t) & (t > 0)
    safe = xp.where(valid, t, 1.0)
    density = xp.exp(-((xp.log(safe) - mu) ** 2) / (2 * sigma**2)) / (
        safe * sigma * math.sqrt(2 * math.pi)
    )
    return xp.where(valid, density, 0.0)


def comfort_penalty(power_rate_w_s: np.ndarray, dt_s: float, p_max_w: float) -> np.ndarray:
    """Comfort term ``(dt / P_max * dP/dt)^2`` (dimensionless, >= 0).

    Parameters
    ----------
    power_rate_w_s
        Rate of change of engine power, W/s.
    dt_s
        Step length, s.
    p_max_w
        Maximum engine power, W.
    """
    xp = namespace(power_rate_w_s)
    return (dt_s / p_max_w * xp.asarray(power_rate_w_s, float)) ** 2


MAX_ABS_MU = 20.0
"""Largest ``|mu|`` of a time-gap law, ln s (exp(20) s is 15 years; beyond, exp overflows)."""
MAX_SIGMA = 10.0
"""Largest ``sigma`` of a time-gap law."""


def check_law(mu: float, sigma: float) -> None:
    """Refuse a time-gap law whose numbers cannot be a lognormal of time gaps.

    Parameters
    ----------
    mu
        Mean of ln T, ln s.
    sigma
        Standard deviation of ln T.

    Raises
    ------
    ConfigError
        Naming the value and its allowed range.
    """
    if not abs(mu) <= MAX_ABS_MU:
        raise ConfigError(
            f"mu must be in [-{MAX_ABS_MU:g}, {MAX_ABS_MU:g}] (ln s; exp(mu) is the median time "
            f"gap), got {mu}"
        )
    if not 0 < sigma <= MAX_SIGMA:
        raise ConfigError(f"sigma must be in (0, {MAX_SIGMA:g}], got {sigma}")


@dataclass(frozen=True)
class RewardConfig:
    """Parameters of the reward.

    The time-gap law (``mu``, ``sigma``, ``t_max_s``, ``source``) comes from calibration
    (``reward.toml``); ``beta`` is a training choice, set in the training config.

    Parameters
    ----------
    mu, sigma
        Lognormal time-gap parameters (mean and standard deviation of ln T, T in s).
    beta
        Weight of the comfort term.
    t_max_s
        Upper end of the time-gap range the distribution was fitted on, s (for reports).
    source
        Where the parameters came from.
    """

    mu: float = STUDY_MU
    sigma: float = STUDY_SIGMA
    beta: float = STUDY_BETA
    t_max_s: float = STUDY_T_MAX_S
    source: str = STUDY_SOURCE

    def __post_init__(self) -> None:
        check_law(self.mu, self.sigma)
        if not (math.isfinite(self.beta) and self.beta >= 0):
            raise ConfigError(f"beta must be non-negative, got {self.beta}")

    def with_law(self, mu: float, sigma: float, t_max_s: float, source: str) -> RewardConfig:
        """The same reward with another time-gap law (``beta`` kept: a training choice)."""
        return replace(self, mu=mu, sigma=sigma, t_max_s=t_max_s, source=source)

    @property
    def mode_s(self) -> float:
        """Most likely time gap of the lognormal, s: ``exp(mu - sigma^2)``."""
        return math.exp(self.mu - self.sigma**2)

    def terms(
        self,
        gap_m: np.ndarray,
        speed_through_water_ms: np.ndarray,
        power_rate_w_s: np.ndarray,
        dt_s: float,
        p_max_w: float,
    ) -> dict[str, np.ndarray]:
        """The reward and its named terms for arrays of states.

        Returns
        -------
        dict
            ``time_gap_s``, ``safety`` (density, 1/s), ``comfort`` (penalty before weighting)
            and ``reward`` (``safety - beta * comfort``).
        """
        t = time_gap_s(gap_m, speed_through_water_ms)
        safety = lognormal_density(t, self.mu, self.sigma)
        comfort = comfort_penalty(power_rate_w_s, dt_s, p_max_w)
        return {
            "time_gap_s": t,
            "safety": safety,
            "comfort": comfort,
            "reward": safety - self.beta * comfort,
        }
