"""Settings of ``aisfollow validate``: which scenarios and controllers, how many episodes."""

from __future__ import annotations

from dataclasses import dataclass

from ais_follow.errors import ConfigError

SCENARIOS = ("ar1", "sine", "rhine", "platoon", "replay")
"""The study's validation scenarios, and the replay of a recorded pair."""
CONTROLLERS = ("rl", "idm")
"""The controllers validate can run: the trained policy and the IDM baseline."""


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
    """

    scenarios: tuple[str, ...] = SCENARIOS
    controllers: tuple[str, ...] = CONTROLLERS
    episodes: int = 500
    seed: int = 2_000_000
    replay_event: int | None = None
    beta: float | None = None

    def __post_init__(self) -> None:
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
        if self.beta is not None and not self.beta >= 0:
            raise ConfigError(f"beta must be non-negative, got {self.beta}")
