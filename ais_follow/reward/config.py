"""Settings of the time-gap fit (`aisfollow fit-reward`) and the fitted law it writes."""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ais_follow.configs import from_dict, read_toml
from ais_follow.errors import AisFollowWarning, ConfigError
from ais_follow.reward.function import (
    STUDY_MU,
    STUDY_SIGMA,
    STUDY_SOURCE,
    STUDY_T_MAX_S,
    RewardConfig,
    check_law,
)

LENGTH_CLASSES_M = (0.0, 86.0, 111.0, 136.0, math.inf)
"""Follower length classes for ``--by length``, m: below 86, 86-110, 111-135, 136 and more."""


FITS = ("cap_aware", "truncated", "plain")
"""The fits ``fit-reward`` makes (see :class:`FitOptions`)."""


@dataclass(frozen=True)
class FitOptions:
    """Settings of a reward fit.

    Parameters
    ----------
    t_max_s
        Upper end of the fitted time-gap range, s.
    per
        ``sample`` (every following sample, the study's choice) or ``event`` (the median time
        gap of each event, one value per event).
    by
        Extra splits reported beside the pooled fit: ``direction`` and/or ``length``.
    n_boot
        Bootstrap replicates (resampling events); 0 turns the intervals off.
    fit
        Which fit ``[time_gap]`` carries as the law (all three are always reported):
        ``cap_aware`` (default: truncated at each sample's own bound ``min(t_max, max_gap /
        v)``, from the ``time_gap_cap_s`` column extraction writes), ``truncated`` (at
        ``t_max`` only) or ``plain`` (the study's: mean and sd of ln T).
    seed
        Seed of the bootstrap.
    """

    t_max_s: float = STUDY_T_MAX_S
    per: str = "sample"
    by: tuple[str, ...] = ()
    n_boot: int = 1000
    fit: str = "cap_aware"
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.t_max_s > 0:
            raise ConfigError(f"t_max must be positive, got {self.t_max_s}")
        if self.per not in ("sample", "event"):
            raise ConfigError(f"per must be 'sample' or 'event', got {self.per!r}")
        unknown = sorted(set(self.by) - {"direction", "length"})
        if unknown:
            raise ConfigError(f"unknown split(s) {unknown}; use direction and/or length")
        if self.fit not in FITS:
            raise ConfigError(f"fit must be one of {list(FITS)}, got {self.fit!r}")
        if self.n_boot < 0:
            raise ConfigError(f"n_boot must be non-negative, got {self.n_boot}")


@dataclass(frozen=True)
class TimeGapLaw:
    """The fitted time-gap law: the ``[time_gap]`` table of a ``reward.toml``.

    Parameters
    ----------
    mu, sigma
        Mean and standard deviation of ln T (T the bow-to-stern time gap in s).
    t_max_s
        Upper end of the range the law was fitted on, s.
    source
        Where the law came from (the file, or the study).
    """

    mu: float = STUDY_MU
    sigma: float = STUDY_SIGMA
    t_max_s: float = STUDY_T_MAX_S
    source: str = STUDY_SOURCE

    def __post_init__(self) -> None:
        check_law(self.mu, self.sigma)
        if not self.t_max_s > 0:
            raise ConfigError(f"t_max_s must be positive, got {self.t_max_s}")

    def apply(self, reward: RewardConfig) -> RewardConfig:
        """``reward`` with this law (its ``beta`` kept)."""
        return reward.with_law(self.mu, self.sigma, self.t_max_s, self.source)


TIME_GAP_REPORT_KEYS = frozenset(
    {
        "fit",
        "n_samples",
        "n_events",
        "mode_s",
        "median_s",
        "per",
        "n_cut_above_t_max",
        "n_without_time_gap",
        "n_non_positive",
        "plain",
        "truncated",
        "cap_aware",
        "n_capped_below_t_max",
        "caps",
        "ci95",
        "goodness_of_fit",
        "by_direction",
        "by_length",
    }
)
"""Keys of ``[time_gap]`` that ``fit-reward`` writes as a report beside the law (not read)."""
REWARD_FILE_TABLES = ("time_gap", "reward", "provenance")
"""Top-level tables a ``reward.toml`` may hold (``[reward]`` only for older files)."""


def load_time_gap_law(path: str | Path) -> TimeGapLaw:
    """Read the time-gap law of a ``reward.toml`` strictly.

    ``[time_gap]`` must hold numeric ``mu``, ``sigma`` and ``t_max_s`` (finite, not strings
    or booleans); any other key there must be one of ``fit-reward``'s report keys, and any
    other top-level table an error. A ``[reward] beta`` from older files is ignored with a
    warning: the comfort weight is a training choice (``[env.reward] beta`` of the training
    config).

    Parameters
    ----------
    path
        A file written by ``aisfollow fit-reward`` (or by hand with the same keys).
    """
    data = read_toml(path)
    unknown = sorted(set(data) - set(REWARD_FILE_TABLES))
    if unknown:
        raise ConfigError(
            f"{path}: unknown table(s) {unknown}; a reward.toml holds {list(REWARD_FILE_TABLES)}"
        )
    if "time_gap" not in data:
        raise ConfigError(f"{path}: needs a [time_gap] table with mu, sigma and t_max_s")
    table = data["time_gap"]
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: [time_gap] must be a table")
    law_keys = {f.name for f in dataclasses.fields(TimeGapLaw)} - {"source"}
    missing = sorted(k for k in ("mu", "sigma") if k not in table)
    if missing:
        raise ConfigError(f"{path} [time_gap]: missing key(s) {missing}")
    unknown = sorted(set(table) - law_keys - TIME_GAP_REPORT_KEYS)
    if unknown:
        raise ConfigError(
            f"{path} [time_gap]: unknown key(s) {unknown}; the law is {sorted(law_keys)}"
        )
    _check_reward_table(data.get("reward", {}), path)
    values = {k: table[k] for k in law_keys if k in table}
    return from_dict(TimeGapLaw, {**values, "source": str(path)}, f"{path} [time_gap]")


def _check_reward_table(table: Any, path: str | Path) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: [reward] must be a table")
    unknown = sorted(set(table) - {"beta", "formula"})
    if unknown:
        raise ConfigError(f"{path} [reward]: unknown key(s) {unknown}")
    if "beta" in table:
        warnings.warn(
            f"{path}: [reward] beta = {table['beta']!r} is ignored; the comfort weight is set "
            "by the training config ([env.reward] beta), or by validate --beta",
            AisFollowWarning,
            stacklevel=2,
        )
