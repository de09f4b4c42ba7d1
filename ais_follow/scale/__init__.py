"""Archive scale: the Dask engine for ingest and extract.

The same results as the in-memory path, on a local or remote Dask cluster.
"""
