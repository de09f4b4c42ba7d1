"""Files that travel with the package: the sample river, the sample events, configs, the policy.

In the repository they live in their own folders (``sample_data/``, ``configs/``,
``models/``); an installed wheel carries the same files under ``ais_follow/_bundled/`` with
the same relative paths (see ``[tool.setuptools.package-dir]`` in ``pyproject.toml``). Every
lookup goes through :func:`bundled`, so code never builds paths from ``__file__`` itself.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

SAMPLE_AXIS = "sample_data/middle_rhine/axis.geojson"
"""The illustrative Middle Rhine axis (km 527.5 to 591)."""
SAMPLE_PROFILE = "sample_data/middle_rhine/profile.csv"
"""The illustrative Middle Rhine profile that belongs to :data:`SAMPLE_AXIS`."""
SAMPLE_EVENTS = "sample_data/synthetic/events.parquet"
"""``extract`` samples of the bundled synthetic day (the default replay events)."""
SHIPPED_POLICY = "models/mix_closing_rate_m200_s15_b8_guard_coast_half"
"""The shipped trained policy folder, the default of ``validate``: the follower nearest to
issue 17's targets (its ``evaluation.md``). ``models/ddpg_paper``, the policy nearest to the
study's own settings and the default before, travels in the wheel beside it."""
CONFIGS = "configs"
"""The training configurations."""


def _root() -> Path:
    """Where the bundled folders are: inside an installed wheel, else the source tree."""
    inside = files("ais_follow") / "_bundled"
    if inside.is_dir():
        return Path(str(inside))
    return Path(__file__).resolve().parents[1]


def bundled(relative: str) -> Path:
    """Path of a bundled file or folder, e.g. ``bundled(SAMPLE_AXIS)``.

    Parameters
    ----------
    relative
        Path relative to the repository root (one of this module's constants, or a file
        under :data:`CONFIGS`).
    """
    return _root() / relative


def config_file(name: str) -> Path:
    """A bundled training config by name (``paper``, ``safe_tgap``, ...), as a path."""
    return bundled(f"{CONFIGS}/{name}.toml")
