"""Interoperation with GIS tools: GeoParquet in and out, movingpandas trajectories."""

from ais_follow.interop.movingpandas import to_movingpandas

__all__ = ["to_movingpandas"]
