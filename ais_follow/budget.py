"""The memory budget that bounds every size a user can ask for.

A size parameter (replay buffer, network width, episodes, workers, synthetic hours, ...) is
refused before any work when what it implies exceeds the budget, with an error naming the
parameter, the estimate and the budget, instead of the machine swapping or the kernel
killing the run. The budget is 16 GiB by default (fits a 24 GiB machine with room for the
libraries and the operating system); set ``AISFOLLOW_MEMORY_GIB`` to change it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ais_follow.errors import ConfigError

BUDGET_VARIABLE = "AISFOLLOW_MEMORY_GIB"
GIB = 1024**3


@dataclass(frozen=True)
class MemoryBudget:
    """How much memory one run may plan for.

    Parameters
    ----------
    gib
        The budget, GiB.
    """

    gib: float = 16.0

    def __post_init__(self) -> None:
        if not 0 < self.gib < 1e6:
            raise ConfigError(f"memory budget must be a positive number of GiB, got {self.gib}")

    @classmethod
    def from_environment(cls) -> MemoryBudget:
        """The budget of ``AISFOLLOW_MEMORY_GIB``, or the default."""
        text = os.environ.get(BUDGET_VARIABLE)
        if text is None:
            return cls()
        try:
            return cls(float(text))
        except ValueError as exc:
            raise ConfigError(f"{BUDGET_VARIABLE}={text!r} is not a number of GiB") from exc

    def check(self, parameter: str, value: object, bytes_needed: float) -> None:
        """Refuse ``parameter`` when ``bytes_needed`` exceeds the budget.

        Parameters
        ----------
        parameter
            The name a user sets (``buffer_size``, ``--episodes``, ...).
        value
            Its value, for the message.
        bytes_needed
            Estimated memory it implies, bytes.

        Raises
        ------
        ConfigError
            Naming the parameter, the estimate and the budget.
        """
        if not bytes_needed <= self.gib * GIB:
            raise ConfigError(
                f"{parameter} = {value} needs about {bytes_needed / GIB:.3g} GiB, over the "
                f"memory budget of {self.gib:g} GiB (set {BUDGET_VARIABLE} to change it)"
            )


def check_size(parameter: str, value: object, bytes_needed: float) -> None:
    """:meth:`MemoryBudget.check` against the budget of the environment."""
    MemoryBudget.from_environment().check(parameter, value, bytes_needed)
