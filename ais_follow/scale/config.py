"""Settings of the Dask engine."""

from __future__ import annotations

from dataclasses import dataclass

from ais_follow.errors import ConfigError
from ais_follow.events.config import WINDOW_HOURS

MAX_WORKERS = 256
"""Most local worker processes (a larger cluster is given by --scheduler)."""


@dataclass(frozen=True)
class DaskOptions:
    """Where and how the Dask engine runs.

    Parameters
    ----------
    workers
        Worker processes of a local cluster (one thread each); ``None``: one per core.
    scheduler
        Address of an existing Dask scheduler (``tcp://host:8786``); overrides ``workers``.
    partition_hours
        Length of the time partitions of ``extract``, h.
    memory_limit
        Memory limit per local worker (Dask syntax, e.g. ``"2GiB"``; ``"auto"``: the machine's
        memory shared among the workers).
    """

    workers: int | None = None
    scheduler: str | None = None
    partition_hours: float = WINDOW_HOURS
    memory_limit: str = "auto"

    def __post_init__(self) -> None:
        if self.workers is not None and not 1 <= self.workers <= MAX_WORKERS:
            raise ConfigError(f"workers must be in [1, {MAX_WORKERS}], got {self.workers}")
        if not self.partition_hours > 0:
            raise ConfigError(f"partition_hours must be positive, got {self.partition_hours}")
