"""Shared fixtures: paths to the shared real AIS data, small file writers, SB3 minibatches,
the experiments/ scripts as modules."""

from __future__ import annotations

import functools
import importlib.util
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from pyais.encode import encode_dict

# JAX's persistent compilation cache, shared by the test workers and the training processes
# the tests start (they inherit the environment), and kept between runs: a program compiled
# once is loaded, not compiled again (its key holds the program, the options and the jax
# version, so a cached program is the one a compile would give). Set before jax is imported;
# a cache a developer set is kept (docs/train.md, "Compile time").
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR",
    str(Path(tempfile.gettempdir()) / f"aisfollow-tests-jax-cache-{os.getuid()}"),
)
# a size bound turns on JAX's file lock around reads and writes: the workers share the cache
os.environ.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(2**30))

SHARED_REAL_AIS = Path(__file__).resolve().parents[2] / "shared" / "data" / "real_ais"
SAMPLE_AIS = Path(__file__).resolve().parents[1] / "sample_data" / "ais"
EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def experiment(name: str):
    """The script ``experiments/<name>.py`` loaded as a module (they are not a package)."""
    spec = importlib.util.spec_from_file_location(name, EXPERIMENTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules[name] = module  # dataclasses in the script look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def real_ais() -> Path:
    """Folder of real AIS sentences from ../shared (skips where absent; CI always has it)."""
    if not SHARED_REAL_AIS.is_dir():
        pytest.skip(f"shared real AIS data not found at {SHARED_REAL_AIS}")
    return SHARED_REAL_AIS


def tag(sentence: str, unix_s: float) -> str:
    """Prefix a sentence with a tag block carrying receiver time ``c``."""
    body = f"s:test,c:{int(unix_s)}"
    checksum = functools.reduce(lambda a, b: a ^ b, body.encode(), 0)
    return f"\\{body}*{checksum:02X}\\{sentence}"


def position_sentences(
    mmsi: int, lat: float, lon: float, sog_kn: float = 8.0, **extra
) -> list[str]:
    """Encode a type 1 position report with pyais."""
    data = {"type": 1, "mmsi": mmsi, "lat": lat, "lon": lon, "speed": sog_kn, "course": 90.0}
    data.update(extra)
    return encode_dict(data, talker_id="AI", sentence_type="VDM")


def random_minibatch(rng: np.random.Generator, size: int, gamma: float) -> tuple:
    """A random minibatch of 32, as ``jax_backend.Batch`` (numpy) and as SB3's samples.

    For the tests that step one update on both backends from the same minibatch. The
    discounts are n-step ones: ``gamma`` to the number of rewards summed (1 to 3).

    Returns
    -------
    tuple
        ``(batch, samples)``: ``ais_follow.rl.jax_backend.Batch`` of float32 numpy arrays,
        and the same values as ``stable_baselines3``'s ``ReplayBufferSamples`` of tensors.
    """
    import torch
    from stable_baselines3.common.type_aliases import ReplayBufferSamples

    from ais_follow.rl import jax_backend as jt

    batch = jt.Batch(
        obs=rng.normal(0, 1, (32, size)).astype(np.float32),
        next_obs=rng.normal(0, 1, (32, size)).astype(np.float32),
        action=rng.uniform(-1, 1, (32, 1)).astype(np.float32),
        reward=rng.normal(0, 1, 32).astype(np.float32),
        terminated=(rng.random(32) < 0.2).astype(np.float32),
        discount=(gamma ** rng.integers(1, 4, 32)).astype(np.float32),
    )
    samples = ReplayBufferSamples(
        observations=torch.as_tensor(batch.obs),
        actions=torch.as_tensor(batch.action),
        next_observations=torch.as_tensor(batch.next_obs),
        dones=torch.as_tensor(batch.terminated[:, None]),
        rewards=torch.as_tensor(batch.reward[:, None]),
        discounts=torch.as_tensor(batch.discount[:, None]),
    )
    return batch, samples


def guarded_world(time_gap_s: float):
    """The validation world with the kept policy's bound (8 / 12 kW/s) and a coast guard.

    The guard has no fixed margin, a 50 m band and a time headway of ``time_gap_s`` s.
    """
    from dataclasses import replace

    from ais_follow.reward.function import RewardConfig
    from ais_follow.validation.scenarios import validation_world

    return replace(
        validation_world(RewardConfig()),
        power_rate_limit_w_s=8000.0,
        power_cut_rate_limit_w_s=12000.0,
        coast_guard=True,
        coast_guard_min_gap_m=0.0,
        coast_guard_band_m=50.0,
        coast_guard_time_gap_s=time_gap_s,
    )
