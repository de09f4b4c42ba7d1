"""Scratch files of intermediate frames: uncompressed Arrow IPC (Feather v2).

Ingest spills its vessel buckets and the Dask engine's extract its time windows here. Such
files are written once and read once, on the same storage, so encoding is what costs:
Arrow IPC has none (with Parquet and Snappy, used before, the whole ingest of a 2 million
row CSV took 6.3 s instead of 5.2 s in one run). The pandas dtypes travel in the schema's
pandas metadata, so a frame reads back as it was written (tested).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pyarrow as pa
from pyarrow import feather

SPILL_SUFFIX = ".arrow"
"""File name suffix of spilled parts."""


def write_spill(frame: pd.DataFrame, path: Path) -> None:
    """Write ``frame`` (without its index) to the scratch file ``path``."""
    table = pa.Table.from_pandas(frame, preserve_index=False)
    feather.write_feather(table, path, compression="uncompressed")


def read_spill(paths: Path | list[Path]) -> pd.DataFrame:
    """Read one spilled part, or several concatenated in order, as a pandas frame.

    Parts are concatenated by pandas, as frames: parts whose dtypes differ (a column of
    small integers without missing values in one, with them in another) then combine as
    ``pandas.concat`` combines them, where Arrow would refuse the different schemas.
    """
    if isinstance(paths, Path):
        return feather.read_table(paths).to_pandas()
    frames = [feather.read_table(p).to_pandas() for p in paths]
    return pd.concat(frames, ignore_index=True) if len(frames) != 1 else frames[0]
