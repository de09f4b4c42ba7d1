"""Tracks and events as movingpandas trajectories (``pip install aisfollow[gis]``)."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import pandas as pd

from ais_follow.errors import AisFollowError

KINDS = ("tracks", "events")


def _movingpandas() -> Any:
    try:
        with warnings.catch_warnings():  # its optional smoothers warn on import
            warnings.simplefilter("ignore", UserWarning)
            import movingpandas
    except ImportError as exc:
        raise AisFollowError(
            "movingpandas is not installed; install it with: pip install 'aisfollow[gis]'"
        ) from exc
    return movingpandas


def _kind_of(frame: pd.DataFrame) -> str:
    if {"event_id", "follower_id", "follower_lat", "follower_lon"} <= set(frame.columns):
        return "events"
    if {"vessel_id", "time", "lat", "lon"} <= set(frame.columns):
        return "tracks"
    raise AisFollowError(
        "not aisfollow tracks (vessel_id, time, lat, lon) or events (event_id, follower_id, "
        f"follower_lat, follower_lon); columns: {list(frame.columns)[:20]}"
    )


def to_movingpandas(data: pd.DataFrame | str | Path, kind: str | None = None) -> Any:
    """Turn aisfollow tracks or following events into a movingpandas ``TrajectoryCollection``.

    Parameters
    ----------
    data
        A tracks or events table, or the path of one (Parquet or GeoParquet).
    kind
        ``"tracks"`` (one trajectory per vessel, id ``vessel_id``) or ``"events"`` (one
        trajectory per event, the follower's positions, id ``event_id``); default: told
        from the columns.

    Returns
    -------
    movingpandas.TrajectoryCollection
        Trajectories in WGS84 (EPSG:4326) with every column of the table kept, times in
        UTC without a zone (movingpandas works in naive times); rows without a position are
        left out, and movingpandas leaves out trajectories of fewer than two points.

    Examples
    --------
    >>> from ais_follow.interop import to_movingpandas
    >>> events = to_movingpandas("out/events.parquet")  # doctest: +SKIP
    >>> events.trajectories[0].get_length()  # m  # doctest: +SKIP
    """
    mpd = _movingpandas()
    import geopandas

    frame = pd.read_parquet(data) if isinstance(data, str | Path) else data
    frame = frame.drop(columns=["geometry"], errors="ignore")
    kind = kind or _kind_of(frame)
    if kind not in KINDS:
        raise AisFollowError(f"kind {kind!r} is not one of {KINDS}")
    lat, lon, ident = (
        ("lat", "lon", "vessel_id")
        if kind == "tracks"
        else ("follower_lat", "follower_lon", "event_id")
    )
    frame = frame.loc[frame[lat].notna() & frame[lon].notna()].reset_index(drop=True)
    if getattr(frame["time"].dt, "tz", None) is not None:  # movingpandas takes naive times
        frame["time"] = frame["time"].dt.tz_convert("UTC").dt.tz_localize(None)
    points = geopandas.GeoDataFrame(
        frame, geometry=geopandas.points_from_xy(frame[lon], frame[lat]), crs="EPSG:4326"
    )
    with warnings.catch_warnings():  # its own use of deprecated pandas arguments
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        return mpd.TrajectoryCollection(points, traj_id_col=ident, t="time")
