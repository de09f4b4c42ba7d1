"""Fuzzing the user-facing readers: every input ends in a result or an AisFollowError.

Random and mutated bytes go through the AIS readers (CSV, NMEA, Parquet), column maps,
training and reward configs, axis files and policy folders. Any other exception is a bug;
on success the cleaning invariant ``rows_in == rows_out + sum(dropped)`` must hold.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import shutil
import tempfile
import warnings
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ais_follow.errors import AisFollowError, AisFollowWarning
from ais_follow.ingest.job import ingest
from tests.conftest import tag

ROOT = Path(__file__).resolve().parents[1]
DMA = (ROOT / "sample_data" / "ais" / "demo_dma.csv").read_bytes()[:6000]
NMEA = (ROOT / "sample_data" / "ais" / "demo_nmea.txt").read_bytes()[:6000]
FUZZ = settings(
    max_examples=100,
    deadline=None,
    derandomize=bool(os.environ.get("CI")),  # CI replays fixed examples; locally they vary
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def _mutate(data: bytes, edits: list[tuple[int, int, bytes]]) -> bytes:
    """Apply (position, delete length, insertion) edits to ``data``."""
    out = bytearray(data)
    for position, length, insert in edits:
        at = position % (len(out) + 1)
        out[at : at + length] = insert
    return bytes(out)


EDITS = st.lists(
    st.tuples(
        st.integers(0, 10_000),
        st.integers(0, 40),
        st.sampled_from(
            [b"", b",", b"\n", b"\x00", b"\xff\xfe", b"None", b"NaN", b"inf", b"-1e308", b'"', b"#"]
        )
        | st.binary(max_size=12),
    ),
    max_size=12,
)


def _ingest_or_clear_error(data: bytes, name: str) -> None:
    folder = Path(tempfile.mkdtemp())
    try:
        path = folder / name
        path.write_bytes(data)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                report = ingest([path], folder / "tracks.parquet")
            except AisFollowError:
                return
        assert report.rows_in == report.rows_out + sum(report.dropped.values())
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@FUZZ
@given(edits=EDITS)
def test_mutated_dma_csv(edits) -> None:
    _ingest_or_clear_error(_mutate(DMA, edits), "dma.csv")


@FUZZ
@given(edits=EDITS)
def test_mutated_nmea(edits) -> None:
    _ingest_or_clear_error(_mutate(NMEA, edits), "log.nmea")


AIS_ARMOUR = "0123456789:;<=>?@ABCDEFGHIJKLMNOPQRSTUVW`abcdefghijklmnopqrstuvw"
"""The 64 characters of the AIS payload armour (6 bits each)."""


def _checksummed(payload: str, fill_bits: int, fragments: str = "1,1,") -> str:
    """An ``!AIVDM`` sentence of ``payload`` with a valid checksum.

    ``fragments`` is the count, number and sequence id fields (``"2,1,3"``: the first of
    two, sequence 3).
    """
    body = f"AIVDM,{fragments},A,{payload},{fill_bits}"
    checksum = functools.reduce(lambda a, b: a ^ ord(b), body, 0)
    return f"!{body}*{checksum:02X}"


@FUZZ
@given(
    sentences=st.lists(
        st.tuples(
            # the first character is the message type: 1 to 28, what the reader uses and not
            st.sampled_from("123456789:;<=>?@ABCDEFGHIJKL"),
            st.text(alphabet=AIS_ARMOUR, max_size=80),
            st.integers(0, 5),
            st.booleans(),  # sent in two fragments
        ),
        min_size=1,
        max_size=12,
    )
)
def test_random_payloads_with_valid_checksums(sentences) -> None:
    # past the checksum every length and bit pattern a transmitter could send reaches pyais
    # and the reader: short, long, cut inside a field, alone or assembled from two fragments
    lines = []
    for i, (kind, rest, fill, split) in enumerate(sentences):
        payload = kind + rest
        if split and len(payload) > 1:
            half = len(payload) // 2
            seq = i % 10
            lines.append(tag(_checksummed(payload[:half], 0, f"2,1,{seq}"), 1714550400 + i))
            lines.append(_checksummed(payload[half:], fill, f"2,2,{seq}"))
        else:
            lines.append(tag(_checksummed(payload, fill), 1714550400 + i))
    good = NMEA.decode().splitlines()[:20]
    _ingest_or_clear_error(("\n".join(good + lines) + "\n").encode(), "valid.nmea")


@FUZZ
@given(data=st.binary(max_size=400))
def test_random_bytes_as_any_input(data: bytes) -> None:
    _ingest_or_clear_error(data, "anything.bin")


@FUZZ
@given(
    header=st.lists(
        st.sampled_from(["vessel_id", "time", "lat", "lon", "sog_ms", "length_m", "x", ""]),
        min_size=1,
        max_size=6,
    ),
    cells=st.lists(
        st.sampled_from(
            ["211000001", "2024-05-01T08:00:00Z", "50.1", "7.6", "None", "", "1e400", "-0", "x"]
        ),
        max_size=30,
    ),
)
def test_generic_csv_tables(header: list[str], cells: list[str]) -> None:
    width = len(header)
    rows = [",".join(cells[i : i + width]) for i in range(0, len(cells), width)]
    _ingest_or_clear_error(("\n".join([",".join(header), *rows]) + "\n").encode(), "t.csv")


TOML_VALUES = st.sampled_from(
    ["1", "-1", "0", "nan", "inf", "1e308", "true", '"5"', "[]", "[0, 0]", "{a = 1}", "1.5"]
)


@FUZZ
@given(
    table=st.sampled_from(["algorithm", "run", "shaping", "env", "env.reward", "nonsense"]),
    key=st.sampled_from(
        ["gamma", "buffer_size", "hidden", "total_steps", "dt_s", "beta", "eval_episodes", "x"]
    ),
    value=TOML_VALUES,
)
def test_training_configs(table: str, key: str, value: str) -> None:
    from ais_follow.rl.config import load_train_config

    folder = Path(tempfile.mkdtemp())
    try:
        path = folder / "c.toml"
        path.write_text(f"[{table}]\n{key} = {value}\n")
        with contextlib.suppress(AisFollowError):
            load_train_config(path)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@FUZZ
@given(
    mu=TOML_VALUES,
    sigma=TOML_VALUES,
    extra=st.sampled_from(["", "t_max_s = 0\n", "n_samples = -1\n", "[reward]\nbeta = 1\n"]),
)
def test_reward_files(mu: str, sigma: str, extra: str) -> None:
    from ais_follow.reward.config import load_time_gap_law

    folder = Path(tempfile.mkdtemp())
    try:
        path = folder / "reward.toml"
        path.write_text(f"[time_gap]\nmu = {mu}\nsigma = {sigma}\n{extra}")
        with contextlib.suppress(AisFollowError), warnings.catch_warnings():
            warnings.simplefilter("ignore", AisFollowWarning)  # the ignored [reward] beta
            load_time_gap_law(path)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@FUZZ
@given(
    columns=st.dictionaries(
        st.sampled_from(["vessel_id", "time", "lat", "lon", "sog", "bogus", "length_m"]),
        st.sampled_from(['"a"', "1", "true", '""']),
        max_size=6,
    ),
    units=st.sampled_from(["", 'sog = "kn"', 'sog = "mph"', 'time = "epoch_s"', "time = 3"]),
)
def test_column_maps(columns: dict[str, str], units: str) -> None:
    from ais_follow.ingest.readers import load_column_map

    folder = Path(tempfile.mkdtemp())
    try:
        path = folder / "map.toml"
        body = "\n".join(f"{k} = {v}" for k, v in columns.items())
        path.write_text(f"[columns]\n{body}\n[units]\n{units}\n")
        with contextlib.suppress(AisFollowError):
            load_column_map(path)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def shipped_policy() -> tuple[dict, bytes]:
    from ais_follow.resources import SHIPPED_POLICY, bundled

    folder = bundled(SHIPPED_POLICY)
    return (
        json.loads((folder / "policy.json").read_text()),
        (folder / "policy.safetensors").read_bytes(),
    )


@FUZZ
@given(
    key=st.sampled_from(["layers", "action", "format", "observation", "activation"]),
    value=st.sampled_from(
        [None, 1, "x", [], [[32, 7]], [[1, 2], [3]], {"low": "a"}, {"low": 2, "high": 1}]
    ),
    cut=st.integers(0, 3000),
)
def test_policy_folders(shipped_policy, key: str, value, cut: int) -> None:
    from ais_follow.rl.policy import load_policy

    description, weights = shipped_policy
    folder = Path(tempfile.mkdtemp())
    try:
        (folder / "policy.json").write_text(json.dumps({**description, key: value}))
        (folder / "policy.safetensors").write_bytes(weights[: len(weights) - cut])
        try:
            actor = load_policy(folder)
        except AisFollowError:
            return
        assert actor.input_size > 0
    finally:
        shutil.rmtree(folder, ignore_errors=True)
