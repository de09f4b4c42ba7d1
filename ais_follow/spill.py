"""Scratch files of intermediate frames: uncompressed Arrow IPC (Feather v2).

Ingest spills its vessel buckets and the Dask engine's extract its time windows here. Such
files are written once and read once, on the same storage, so encoding is what costs:
Arrow IPC has none (Parquet with Snappy, used before, made the bucket spill of a 2 million
row CSV about 0.7 s slower). The pandas dtypes travel in the schema's pandas metadata, so a
frame reads back as it was written (tested through both engines' equality tests).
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
    """Read one spilled part, or several concatenated in order, as a pandas frame."""
    items = [paths] if isinstance(paths, Path) else paths
    return pa.concat_tables([feather.read_table(p) for p in items]).to_pandas()
