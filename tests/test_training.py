"""DDPG training: end to end, weights-only policy round trip, resume after a kill, config errors.

No test asserts learning quality: the budgets here are far too small for that.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ais_follow.errors import ConfigError
from ais_follow.rl.config import (
    AlgorithmConfig,
    RunConfig,
    TrainConfig,
    load_run_env,
    load_train_config,
)
from ais_follow.rl.evaluation import better, evaluate
from ais_follow.rl.job import train_run
from ais_follow.rl.policy import NumpyActor, export_onnx, load_policy, save_policy
from ais_follow.rl.sb3_backend import actor_from_model, make_model
from ais_follow.sim.observation import ObservationSpec
from ais_follow.sim.simulator import EnvConfig

SMALL = TrainConfig(
    algorithm=AlgorithmConfig(learning_starts=200, buffer_size=5000),
    run=RunConfig(total_steps=1500, eval_every=500, eval_episodes=10, checkpoint_every=500),
)


def test_short_training_end_to_end(tmp_path: Path) -> None:
    # with the engine's change of power bounded (20 kW/s) and the coast guard, which the
    # policy keeps
    config = replace(SMALL, env=EnvConfig(power_rate_limit_w_s=2e4, coast_guard=True))
    summary = train_run(config, tmp_path, seed=0)
    for name in (
        "policy.safetensors",
        "policy.json",
        "config.toml",
        "progress.csv",
        "curve.png",
        "summary.json",
    ):
        assert (tmp_path / name).exists(), name
    rows = list(csv.DictReader((tmp_path / "progress.csv").open()))
    assert [int(r["step"]) for r in rows] == [500, 1000, 1500]
    assert summary["steps"] == 1500
    policy = json.loads((tmp_path / "policy.json").read_text())
    assert policy["layers"] == [[32, 7], [32, 32], [1, 32]]
    assert policy["training"]["algorithm"]["gamma"] == 0.95
    assert load_policy(tmp_path).power_rate_limit_w_s == 2e4
    assert load_policy(tmp_path).coast_guard == config.env.coast_guard_params()
    assert not list(tmp_path.rglob("*.pkl"))  # nothing pickled
    assert not list(tmp_path.rglob("*.zip"))
    # TensorBoard logs (tensorboard is in the dev extra): evaluations and SB3's own figures
    assert summary["tensorboard"] is True
    assert list((tmp_path / "tensorboard" / "eval").glob("events.out.tfevents.*"))
    assert list((tmp_path / "tensorboard" / "sb3").rglob("events.out.tfevents.*"))


def test_weights_only_policy_acts_like_the_model(tmp_path: Path) -> None:
    model = make_model(SMALL, seed=1)
    model.learn(total_timesteps=400)
    actor = actor_from_model(model)
    save_policy(tmp_path, actor, ObservationSpec.from_env(SMALL.env), {"note": "test"})
    loaded = load_policy(tmp_path)
    assert loaded.observation == ObservationSpec.from_env(SMALL.env)
    obs = np.random.default_rng(0).normal(0.5, 0.3, (64, 7)).astype(np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(loaded(obs), expected[:, 0], atol=1e-5)
    assert loaded(obs[0]) == pytest.approx(float(expected[0, 0]), abs=1e-5)
    assert (loaded(obs) >= 0).all()
    assert (loaded(obs) <= 1).all()


def test_onnx_export_gives_the_actor_actions(tmp_path: Path) -> None:
    onnx = pytest.importorskip("onnx", reason="the onnx extra is not installed")
    from onnx.reference import ReferenceEvaluator

    rng = np.random.default_rng(3)
    actor = NumpyActor(
        (rng.normal(size=(32, 7)), rng.normal(size=(32, 32)), rng.normal(size=(1, 32))),
        (rng.normal(size=32), rng.normal(size=32), rng.normal(size=1)),
    )
    export_onnx(actor, tmp_path / "policy.onnx")
    onnx.checker.check_model(str(tmp_path / "policy.onnx"))
    obs = rng.normal(0.5, 0.3, (50, 7)).astype(np.float32)
    (got,) = ReferenceEvaluator(str(tmp_path / "policy.onnx")).run(None, {"observation": obs})
    assert got.shape == (50, 1)
    np.testing.assert_allclose(got[:, 0], actor(obs), atol=1e-5)
    assert got.min() >= 0.0
    assert got.max() <= 1.0
    assert got.std() > 0.01  # not a constant
    assert "W/s" not in onnx.load(str(tmp_path / "policy.onnx")).doc_string
    # a policy's power-rate bound is outside the graph, and its doc string says so
    export_onnx(replace(actor, power_rate_limit_w_s=8000.0), tmp_path / "bounded.onnx")
    assert "at most 8000 W/s (apply" in onnx.load(str(tmp_path / "bounded.onnx")).doc_string
    faster_cut = replace(actor, power_rate_limit_w_s=8000.0, power_cut_rate_limit_w_s=2e4)
    export_onnx(faster_cut, tmp_path / "cut.onnx")
    doc = onnx.load(str(tmp_path / "cut.onnx")).doc_string
    assert "at most 8000 W/s up and 20000 W/s down (apply" in doc
    # the command does the same from a policy folder
    from aisfollow_cli.main import app
    from typer.testing import CliRunner

    save_policy(tmp_path / "p", actor, ObservationSpec.from_env(EnvConfig()), {"note": "test"})
    result = CliRunner().invoke(
        app, ["export-onnx", str(tmp_path / "p"), "--out", str(tmp_path / "cli.onnx")]
    )
    assert result.exit_code == 0, result.output
    assert "input (n, 7)" in " ".join(result.output.split())
    (again,) = ReferenceEvaluator(str(tmp_path / "cli.onnx")).run(None, {"observation": obs})
    np.testing.assert_allclose(again, got, atol=1e-6)


@pytest.mark.parametrize("name", ["ddpg", "sac"])  # SAC: no OU noise, a learned coefficient
def test_resume_continues_where_the_run_stopped(tmp_path: Path, name: str) -> None:
    algorithm = replace(SMALL.algorithm, name=name)
    first = TrainConfig(
        algorithm=algorithm,
        run=RunConfig(total_steps=1000, eval_every=500, eval_episodes=5, checkpoint_every=500),
    )
    train_run(first, tmp_path, seed=2)
    state = json.loads((tmp_path / "checkpoints" / "step_000001000" / "state.json").read_text())
    assert state["num_timesteps"] == 1000
    assert state["buffer_pos"] == 1000
    longer = TrainConfig(
        algorithm=algorithm,
        run=RunConfig(total_steps=1500, eval_every=500, eval_episodes=5, checkpoint_every=500),
    )
    summary = train_run(longer, tmp_path, seed=2, resume=True)
    assert summary["steps"] == 1500
    assert load_policy(tmp_path).weights[-1].shape == (1, 32)  # the kept policy: one output
    rows = list(csv.DictReader((tmp_path / "progress.csv").open()))
    assert [int(r["step"]) for r in rows] == [500, 1000, 1500]
    after = json.loads((tmp_path / "checkpoints" / "step_000001500" / "state.json").read_text())
    assert after["buffer_pos"] == 1500  # the replay buffer was restored, not refilled


def test_killed_run_resumes_from_its_checkpoint(tmp_path: Path) -> None:
    config = tmp_path / "train.toml"
    config.write_text(
        "[algorithm]\nlearning_starts = 200\nbuffer_size = 20000\n"
        "[run]\ntotal_steps = 20000\neval_every = 500\neval_episodes = 5\ncheckpoint_every = 500\n"
    )
    out = tmp_path / "run"
    command = [
        sys.executable,
        "-m",
        "ais_follow",
        "train",
        "--config",
        str(config),
        "--out",
        str(out),
        "-q",
    ]
    process = subprocess.Popen(
        command, cwd=Path(__file__).resolve().parents[1], start_new_session=True
    )
    try:
        deadline = time.monotonic() + 120
        while not (out / "checkpoints" / "step_000001000").exists():
            assert process.poll() is None, "training ended before its first checkpoints"
            assert time.monotonic() < deadline, "no checkpoint within 120 s"
            time.sleep(0.2)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    killed_at = max(
        int(p.name.split("_")[1])
        for p in (out / "checkpoints").glob("step_*")
        if not p.name.endswith(".tmp")
    )
    assert killed_at < 20000
    resumed = subprocess.run(
        [*command[:-1], "--resume", "--steps", str(killed_at + 500), "-q"],
        cwd=Path(__file__).resolve().parents[1],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert resumed.returncode == 0, resumed.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == killed_at + 500
    steps = [int(r["step"]) for r in csv.DictReader((out / "progress.csv").open())]
    assert steps == sorted(set(steps))  # continued, not restarted
    assert steps[-1] == killed_at + 500


def test_config_validation(tmp_path: Path) -> None:
    path = tmp_path / "train.toml"
    path.write_text("[algorithm]\ngama = 0.9\n")
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['gama'\]"):
        load_train_config(path)
    path.write_text("[algorithm]\ngamma = 1.5\n")
    with pytest.raises(ConfigError, match="gamma must be in"):
        load_train_config(path)
    path.write_text("[run]\ntotal_steps = 'many'\n")
    with pytest.raises(ConfigError, match="expected an integer"):
        load_train_config(path)
    path.write_text("[run\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_train_config(path)
    with pytest.raises(ConfigError, match="cannot read"):
        load_train_config(tmp_path / "missing.toml")
    paper = load_train_config(Path(__file__).resolve().parents[1] / "configs" / "paper.toml")
    assert paper == TrainConfig()  # the shipped file is the built-in default
    with pytest.raises(ConfigError, match="no checkpoint"):
        train_run(SMALL, tmp_path / "empty", resume=True)


def test_best_policy_rule_is_safety_then_comfort_then_return() -> None:
    def result(collisions: int, rate: float, ret: float) -> dict[str, float]:
        return {
            "collisions": collisions,
            "groundings": 0,
            "rms_power_rate_w_s": rate,
            "mean_return": ret,
        }

    safe_smooth_low = result(0, 5e3, 0.9)
    safe_jerky_high = result(0, 90e3, 1.3)
    unsafe = result(2, 1e3, 1.5)
    assert better(safe_smooth_low, unsafe)
    assert not better(unsafe, safe_jerky_high)
    # without a comfort limit the return decides; with one, comfort comes first
    assert better(safe_jerky_high, safe_smooth_low)
    assert not better(safe_jerky_high, safe_smooth_low, comfort_limit_w_s=10e3)
    assert better(safe_smooth_low, safe_jerky_high, comfort_limit_w_s=10e3)
    assert better(result(0, 6e3, 1.0), safe_smooth_low, comfort_limit_w_s=10e3)


def test_shipped_policy_passes_its_gate() -> None:
    """The committed models/ddpg_paper still meets the gate it was selected on."""
    folder = Path(__file__).resolve().parents[1] / "models" / "ddpg_paper"
    actor = load_policy(folder)
    env = load_run_env(folder)
    assert env is not None
    assert env.processes.min_depth_below_keel_m == 0.3
    result = evaluate(actor, env, episodes=100, seed=1_000_000)
    assert result["collisions"] == 0
    assert result["groundings"] == 0
    assert result["rms_power_rate_w_s"] <= 10e3
    assert result["min_gap_m"] > 0


def test_td3_trains_and_its_policy_acts_like_the_model(tmp_path: Path) -> None:
    config = TrainConfig(
        algorithm=AlgorithmConfig(name="td3", learning_starts=100, buffer_size=2000),
        run=RunConfig(total_steps=400, eval_every=400, eval_episodes=5, checkpoint_every=400),
    )
    model = make_model(config, seed=2)
    assert type(model).__name__ == "TD3"
    assert model.policy_delay == 2
    summary = train_run(config, tmp_path, seed=2)
    assert summary["steps"] == 400
    loaded = load_policy(tmp_path)
    model.learn(total_timesteps=200)
    actor = actor_from_model(model)  # the twin critics do not change the actor's shape
    obs = np.random.default_rng(0).normal(0.5, 0.3, (16, 7)).astype(np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(actor(obs), expected[:, 0], atol=1e-5)
    assert loaded.weights[0].shape == (32, 7)
    with pytest.raises(ConfigError, match=r"one of \['ddpg', 'td3', 'sac'\]"):
        AlgorithmConfig(name="ppo")


def test_tampered_checkpoints_are_errors_naming_the_file(tmp_path: Path) -> None:
    config = TrainConfig(
        algorithm=SMALL.algorithm,
        run=RunConfig(total_steps=500, eval_every=500, eval_episodes=2, checkpoint_every=500),
    )
    train_run(config, tmp_path, seed=1)
    checkpoint = tmp_path / "checkpoints" / "step_000000500"
    state_path = checkpoint / "state.json"
    good = json.loads(state_path.read_text())
    longer = TrainConfig(
        algorithm=SMALL.algorithm,
        run=RunConfig(total_steps=1000, eval_every=500, eval_episodes=2, checkpoint_every=500),
    )
    for key, value in (("num_timesteps", 10**18), ("buffer_pos", -1), ("buffer_full", "yes")):
        state_path.write_text(json.dumps({**good, key: value}))
        with pytest.raises(ConfigError, match=f"state.json: {key}"):
            train_run(longer, tmp_path, seed=1, resume=True)
    state_path.write_text(json.dumps(good))
    (checkpoint / "policy_state.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ConfigError, match="step_000000500: checkpoint cannot be restored"):
        train_run(longer, tmp_path, seed=1, resume=True)


@pytest.mark.parametrize(
    "name",
    [
        "mix_closing_rate",
        "mix_closing_rate_m200_s15",
        "mix_closing_rate_m200_s15_b8",
        "mix_closing_rate_m200_s15_b8_guard_hold",
        "mix_closing_rate_m200_s15_b8_guard_coast_half",
    ],
)
def test_a_kept_mix_policy_scores_its_stored_evaluation(name: str) -> None:
    """A kept leader-mix policy, reloaded, scores on its training world what its run stored."""
    folder = Path(__file__).resolve().parents[1] / "models" / name
    env = load_run_env(folder)
    assert env is not None
    assert env.processes.mixes_leaders  # the training mix of powered and AR(1) leaders
    best = json.loads((folder / "summary.json").read_text())["best"]
    policy = load_policy(folder)
    # the policy carries the engine's power-rate bound it was trained with (0: none)
    assert policy.power_rate_limit_w_s == env.power_rate_limit_w_s
    assert policy.coast_guard == env.coast_guard_params()  # and its coast guard (None: none)
    result = evaluate(policy, env, episodes=100, seed=1_000_000)
    assert result["collisions"] == best["collisions"] == 0
    assert result["groundings"] == best["groundings"] == 0
    assert result["mean_return"] == pytest.approx(best["mean_return"], rel=1e-6)
    assert result["min_gap_m"] == pytest.approx(best["min_gap_m"], rel=1e-6)
