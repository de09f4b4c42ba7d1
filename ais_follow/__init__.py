"""aisfollow: from inland AIS tracks to a calibrated vessel-following controller.

Importing the package registers the gymnasium environment ``aisfollow/VesselFollowing-v0``
by its entry-point string, as highway-env does; the simulator itself is imported only when
the environment is made.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("aisfollow")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
    __version__ = "0.0.0+unknown"

ENV_ID = "aisfollow/VesselFollowing-v0"
"""The gymnasium id of the vessel-following environment."""
ENV_ENTRY_POINT = "ais_follow.sim.env:VesselFollowingEnv"


def register_envs() -> None:
    """Register :data:`ENV_ID` with gymnasium (idempotent; a no-op without gymnasium)."""
    try:
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium is a dependency
        return
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENV_ENTRY_POINT)


register_envs()

__all__ = ["ENV_ID", "__version__", "register_envs"]
