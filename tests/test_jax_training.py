"""The JAX training backend: SB3 equivalence of one update, run folders, resume, seeds, learning.

No timing here (that is ``benchmarks/train.py``).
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

from ais_follow.rl.config import AlgorithmConfig, RunConfig, ShapingConfig, TrainConfig
from ais_follow.rl.jax_job import train_jax
from ais_follow.rl.job import train
from ais_follow.rl.policy import load_policy
from ais_follow.sim.observation import ObservationSpec
from ais_follow.sim.processes import AR1, ProcessConfig
from ais_follow.sim.simulator import EnvConfig
from tests.conftest import random_minibatch

jax = pytest.importorskip("jax", reason="the JAX backend needs the 'jax' extra")
jt = pytest.importorskip("ais_follow.rl.jax_backend")
jnp = jax.numpy

SMALL = TrainConfig(
    algorithm=AlgorithmConfig(learning_starts=200, buffer_size=5000),
    run=RunConfig(total_steps=1500, eval_every=500, eval_episodes=10, checkpoint_every=500),
)


def _sb3_layers(sequential: object) -> tuple:
    import torch

    linear = [m for m in sequential if isinstance(m, torch.nn.Linear)]
    return tuple(
        (jnp.asarray(m.weight.detach().numpy()), jnp.asarray(m.bias.detach().numpy()))
        for m in linear
    )


def _networks(model: object, critics: int) -> object:
    return jt.Networks(
        actor=_sb3_layers(model.actor.mu),
        critics=tuple(_sb3_layers(model.critic.q_networks[k]) for k in range(critics)),
        actor_target=_sb3_layers(model.actor_target.mu),
        critics_target=tuple(
            _sb3_layers(model.critic_target.q_networks[k]) for k in range(critics)
        ),
    )


def _assert_networks_equal(jax_nets: object, model: object, critics: int) -> None:
    expected = _networks(model, critics)
    for got, want in zip(
        jax.tree_util.tree_leaves(jax_nets), jax.tree_util.tree_leaves(expected), strict=True
    ):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", ["ddpg", "td3"])
def test_an_update_matches_stable_baselines3(name: str) -> None:
    """From the same weights, minibatches and noise: critic, actor and targets as SB3's.

    The minibatches carry n-step discounts (gamma to 1 to 3 rewards summed).
    """
    import torch

    from ais_follow.rl.sb3_backend import make_model

    algo = AlgorithmConfig(name=name, learning_starts=0, batch_size=32, tau=0.05, gamma=0.97)
    config = TrainConfig(algorithm=algo, env=EnvConfig(time_gap_observation=True))
    from stable_baselines3.common.logger import Logger

    model = make_model(config, seed=0)
    model.set_logger(Logger(folder=None, output_formats=[]))
    critics = jt.n_critics(algo)
    nets = _networks(model, critics)
    opt = jt.optimiser(algo)
    actor_opt, critic_opt = opt.init(nets.actor), opt.init(nets.critics)
    n_updates = jnp.zeros((), jnp.int64)
    rng = np.random.default_rng(1)
    size = ObservationSpec.from_env(config.env).size
    # TD3 updates its actor every second update: two updates exercise both branches
    for update in range(2):
        batch, samples = random_minibatch(rng, size, algo.gamma)
        model.replay_buffer.sample = lambda *_, s=samples, **__: s
        torch.manual_seed(100 + update)
        # TD3's first random draw in train() is its target noise, from the actions' shape
        noise = torch.zeros(32, 1).normal_(0, 1.0).numpy()
        torch.manual_seed(100 + update)
        model.train(gradient_steps=1, batch_size=32)
        nets, actor_opt, critic_opt, n_updates = jt.update(
            algo,
            nets,
            actor_opt,
            critic_opt,
            n_updates,
            jt.Batch(*(None if a is None else jnp.asarray(a) for a in batch)),
            jnp.asarray(noise),
        )
        _assert_networks_equal(nets, model, critics)
    assert int(n_updates) == model._n_updates == 2


@pytest.mark.parametrize("added", [37, 113])  # the ring buffer partly filled, and wrapped
def test_n_step_minibatches_are_stable_baselines3s(added: int) -> None:
    """Every row of a replay buffer sampled as SB3's NStepReplayBuffer samples it.

    Episodes end by termination and by truncation inside the n steps; a wrapped buffer's
    newest row must not run on into the oldest one.
    """
    from gymnasium import spaces
    from stable_baselines3.common.buffers import NStepReplayBuffer

    size, k, n_steps, gamma = 50, 3, 6, 0.9
    buffer = NStepReplayBuffer(
        size,
        spaces.Box(-10, 10, (k,), np.float32),
        spaces.Box(-1, 1, (1,), np.float32),
        device="cpu",
        n_steps=n_steps,
        gamma=gamma,
    )
    rng = np.random.default_rng(added)
    rows = np.zeros((size, 2 * k + jt.ROW_FLAGS), np.float32)
    for t in range(added):
        obs, next_obs = rng.normal(0, 1, (2, 1, k)).astype(np.float32)
        action = rng.uniform(-1, 1, (1, 1)).astype(np.float32)
        reward = rng.normal(0, 1, 1).astype(np.float32)
        terminated, truncated = rng.random() < 0.05, rng.random() < 0.05
        ended = terminated or truncated
        info = [{"TimeLimit.truncated": truncated and not terminated}]
        buffer.add(obs, next_obs, action, reward, np.array([ended]), info)
        rows[t % size] = np.concatenate(
            [obs[0], next_obs[0], action[0], reward, [float(terminated), float(ended)]]
        )
    index = np.arange(min(added, size))
    want = buffer._get_samples(index)
    got = jt.gather_n_step(
        jnp.asarray(rows), jnp.asarray(added), jnp.asarray(index), n_steps, gamma
    )
    pairs = {
        "obs": want.observations,
        "next_obs": want.next_observations,
        "action": want.actions,
        "reward": want.rewards[:, 0],
        "terminated": want.dones[:, 0],
        "discount": want.discounts[:, 0],
    }
    # float32 sums of up to n_steps terms of order 1, added in another order than torch's:
    # a near-cancelling return may differ by a few ulp (6e-8 seen), hence the atol; a wrong
    # discount (0.1 % off: 8e-3) or a row run on past an episode's end is far outside it
    for name, expected in pairs.items():
        np.testing.assert_allclose(
            np.asarray(getattr(got, name)), expected.numpy(), rtol=1e-6, atol=1e-6, err_msg=name
        )
    # the actor's temporal smoothness term compares with the observation one step on
    np.testing.assert_array_equal(np.asarray(got.successor_obs), rows[index, k : 2 * k])
    one = jt.gather_n_step(jnp.asarray(rows), jnp.asarray(added), jnp.asarray(index), 1, gamma)
    np.testing.assert_array_equal(np.asarray(one.reward), rows[index, 2 * k + 1])
    np.testing.assert_array_equal(np.asarray(one.next_obs), rows[index, k : 2 * k])
    np.testing.assert_array_equal(np.asarray(one.successor_obs), rows[index, k : 2 * k])
    np.testing.assert_allclose(np.asarray(one.discount), gamma, rtol=1e-7)
    summed = np.log(np.asarray(got.discount)) / np.log(gamma)
    assert summed.min() >= 1
    assert summed.max() == pytest.approx(n_steps)  # some full sums
    assert (summed < n_steps - 0.5).any()  # and some cut by an episode's end


def test_jax_run_writes_the_run_folder_and_its_policy_acts_as_in_memory(tmp_path: Path) -> None:
    # with the engine's change of power bounded (20 kW/s), which the policy keeps, and the
    # terms added to the actor's loss on (their compiled path)
    config = replace(
        SMALL,
        algorithm=replace(
            SMALL.algorithm,
            temporal_smoothness=1.0,
            spatial_smoothness=1.0,
            preactivation_penalty=0.01,
        ),
        env=EnvConfig(
            time_gap_observation=True,
            power_rate_limit_w_s=2e4,
            coast_guard=True,
            coast_guard_leader_slowdown_ms=1.0,
            coast_guard_leader_decel_filter_s=60.0,  # the guard's filter in the compiled step
        ),
    )
    [summary] = train(config, tmp_path, [3], backend="jax")
    for name in (
        "policy.safetensors",
        "policy.json",
        "config.toml",
        "progress.csv",
        "curve.png",
        "summary.json",
    ):
        assert (tmp_path / name).exists(), name
    assert not list(tmp_path.rglob("*.pkl"))
    rows = list(csv.DictReader((tmp_path / "progress.csv").open()))
    assert [int(r["step"]) for r in rows] == [500, 1000, 1500]
    assert summary["steps"] == 1500
    assert summary["backend"] == "jax"
    policy = json.loads((tmp_path / "policy.json").read_text())
    assert policy["layers"] == [[32, 8], [32, 32], [1, 32]]
    assert policy["training"]["backend"] == "jax"
    assert (policy["action"]["power_rate_limit_w_s"], policy["action"]["dt_s"]) == (2e4, 1.0)
    block = policy["action"]["coast_guard"]
    assert block["cut_rate_w_s"] == 2e4  # trained behind the guard
    assert (block["leader_decel_filter_s"], block["leader_decel_horizon_s"]) == (60.0, 60.0)
    saved = (tmp_path / "config.toml").read_text()
    assert 'backend = "jax"' in saved
    assert "temporal_smoothness = 1.0" in saved
    assert "preactivation_penalty = 0.01" in saved
    # the numpy actor of a state acts as the compiled actor in memory
    state, _ = jt.restore_checkpoint(config, 3, tmp_path / "checkpoints" / "step_000001500")
    obs = np.random.default_rng(0).normal(0, 1, (50, 8)).astype(np.float32)
    in_memory = np.asarray(jt.env_action(jt.mlp(state.nets.actor, jnp.asarray(obs), "tanh")))
    np.testing.assert_allclose(jt.numpy_actor(state.nets.actor)(obs), in_memory[:, 0], atol=1e-6)
    # the reloaded best policy scores in the numpy rollout what the run's compiled
    # evaluation gave it in memory at its step (500 steps x 10 episodes of its actions)
    from ais_follow.rl.evaluation import evaluate

    figures = evaluate(load_policy(tmp_path), config.env, 10, config.run.eval_seed)
    best = json.loads((tmp_path / "summary.json").read_text())["best"]
    assert figures["mean_return"] == pytest.approx(best["mean_return"], rel=1e-6)
    assert figures["collisions"] == best["collisions"]


def test_a_seed_does_not_depend_on_its_group_and_repeats_exactly(tmp_path: Path) -> None:
    config = replace(SMALL, run=replace(SMALL.run, total_steps=1000, eval_every=500))
    final = "checkpoints/step_000001000"
    reported: list[tuple] = []  # the progress reports of the latest run

    def run(name: str, seeds: list[int], cores: int) -> tuple[dict, dict]:
        """Final network weights and progress.csv text per seed."""
        folders = [tmp_path / name / f"seed_{s}" for s in seeds]
        reported.clear()
        train_jax(config, folders, seeds, cores=cores, progress=lambda *a: reported.append(a))
        weights = {}
        for seed, folder in zip(seeds, folders, strict=True):
            state, _ = jt.restore_checkpoint(config, seed, folder / final)
            weights[seed] = [np.asarray(leaf) for leaf in jax.tree_util.tree_leaves(state.nets)]
        progress = {
            s: (f / "progress.csv").read_text() for s, f in zip(seeds, folders, strict=True)
        }
        return weights, progress

    alone, alone_progress = run("alone", [3], cores=1)
    for name, seeds, cores in (("group", [1, 3, 5], 1), ("split", [3, 8, 9, 10], 2)):
        shared, shared_progress = run(name, seeds, cores)
        for a, b in zip(alone[3], shared[3], strict=True):
            np.testing.assert_array_equal(a, b)
        # the evaluations too (steps/s aside)
        strip = [row.rsplit(",", 1)[0] for row in alone_progress[3].splitlines()]
        assert strip == [row.rsplit(",", 1)[0] for row in shared_progress[3].splitlines()]
        # progress reaches the end, relayed from the group processes where there are two
        assert reported[-1][0] == 1000
        assert reported[-1][1]["step"] == 1000
    again, _ = run("again", [3], cores=1)
    for a, b in zip(alone[3], again[3], strict=True):
        np.testing.assert_array_equal(a, b)
    other, _ = run("other", [4], cores=1)
    assert not all(np.array_equal(a, b) for a, b in zip(alone[3], other[4], strict=True))


def test_killed_jax_run_resumes_from_its_checkpoint(tmp_path: Path) -> None:
    config = tmp_path / "train.toml"
    config.write_text(
        "[algorithm]\nlearning_starts = 200\nbuffer_size = 20000\n"
        "[run]\ntotal_steps = 400000\neval_every = 2000\neval_episodes = 5\n"
        "checkpoint_every = 2000\n"
    )
    out = tmp_path / "run"
    command = [
        sys.executable,
        "-m",
        "ais_follow",
        "train",
        "--backend",
        "jax",
        "--config",
        str(config),
        "--seeds",
        "0,1",
        "--out",
        str(out),
        "-q",
    ]
    root = Path(__file__).resolve().parents[1]
    process = subprocess.Popen(command, cwd=root, start_new_session=True)
    try:
        deadline = time.monotonic() + 600  # a guard against a hang, not a timing
        # two seeds on two cores are two groups (processes), each at its own pace
        while min(_newest_checkpoint(out / f"seed_{s}") for s in (0, 1)) < 4000:
            assert process.poll() is None, "training ended before its checkpoints"
            assert time.monotonic() < deadline, "no checkpoint within 600 s"
            time.sleep(0.2)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    total = max(_newest_checkpoint(out / f"seed_{s}") for s in (0, 1)) + 4000
    # the evaluations a resume must carry over (a restart would re-time their steps/s)
    before = {}
    for seed in (0, 1):
        newest = (
            out
            / f"seed_{seed}"
            / "checkpoints"
            / f"step_{_newest_checkpoint(out / f'seed_{seed}'):09d}"
        )
        before[seed] = json.loads((newest / "state.json").read_text())["rows"]
    resumed = subprocess.run(
        [*command[:-1], "--resume", "--steps", str(total), "-q"],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert resumed.returncode == 0, resumed.stderr
    for seed in (0, 1):
        folder = out / f"seed_{seed}"
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["steps"] == total
        steps = [int(r["step"]) for r in csv.DictReader((folder / "progress.csv").open())]
        assert steps == list(range(2000, total + 1, 2000))
        rows = list(csv.DictReader((folder / "progress.csv").open()))
        carried = [float(r["steps_per_s"]) for r in rows[: len(before[seed])]]
        assert carried == [r["steps_per_s"] for r in before[seed]]  # continued, not restarted
        kept = sorted(p.name for p in (folder / "checkpoints").iterdir())
        assert kept == [f"step_{total - 2000:09d}", f"step_{total:09d}"]  # the newest two
    assert (out / "summary.csv").exists()


def _newest_checkpoint(folder: Path) -> int:
    """The step of a run folder's newest complete checkpoint (0 if none)."""
    return max(
        (
            int(p.name.removeprefix("step_"))
            for p in (folder / "checkpoints").glob("step_*")
            if (p / "state.json").exists()
        ),
        default=0,
    )


def constant_powers(config: TrainConfig) -> float:
    """The best mean return of constant powers 0, 0.1, ..., 1 on the evaluation episodes."""
    from ais_follow.sim.rollout import evaluate_rollout

    run = config.run
    best = -np.inf
    for share in np.linspace(0.0, 1.0, 11):

        def act(state: object, share: float = share) -> np.ndarray:
            return np.full(np.shape(state.speed_ms), share)

        figures = evaluate_rollout(config.env, act, run.eval_episodes, run.eval_seed)
        best = max(best, figures["mean_return"])
    return best


@pytest.mark.parametrize("name", ["td3", "sac"])
def test_jax_td3_and_sac_learn_to_beat_every_constant_power(tmp_path: Path, name: str) -> None:
    """Easy variant: the median of 8 seeds beats the best constant power on the same episodes.

    The leader holds 3 m/s through the water (its AR(1) process has no innovations, so it sits
    at the floor), the step is 5 s (an action shows in the gap within tens of steps, not
    hundreds), and the algorithm is TD3 (or SAC) with the shipped config's settings, SB3's
    default tau 0.005 and minibatches of 128. Measured here (December 2026): best constant power
    0.408; TD3 over seeds 100 to 115 (not the test's): final returns 0.19 to 0.51, median 0.46,
    12 of 16 above 0.408. DDPG with the same settings is not reliable at this budget: over seeds
    0 to 15 six seeds saturate at zero power (0.193, a known DDPG failure) and the median is
    0.34; with rewards scaled by 10 or 1 instead of 100, medians 0.38 and 0.41 (seeds 100 to
    115). SAC with the same settings (entropy coefficient learned from 1.0 towards -1 nat),
    seeds 100 to 107 (not the test's): all 8 above 0.408, 0.447 to 0.515, median 0.498.
    """
    steady_leader = ProcessConfig(leader_speed=AR1(0.0, 0.0, 0.0))
    env = EnvConfig(
        processes=replace(steady_leader, min_leader_speed_through_water_ms=3.0),
        initial_gap_m=400.0,
        dt_s=5.0,
        episode_steps=200,
        time_gap_observation=True,
    )
    config = TrainConfig(
        algorithm=AlgorithmConfig(
            name=name,
            gamma=0.99,
            tau=0.005,
            batch_size=128,
            learning_starts=1000,
            buffer_size=20_000,
        ),
        shaping=ShapingConfig(reward_scale=100.0, collision_penalty=100.0),
        run=RunConfig(total_steps=20_000, eval_every=20_000, eval_episodes=50),
        env=env,
    )
    results = train(config, tmp_path, list(range(8)), backend="jax")
    returns = [r["final"]["mean_return"] for r in results]
    assert float(np.median(returns)) > constant_powers(config)


def test_tampered_jax_checkpoints_are_errors_naming_the_folder(tmp_path: Path) -> None:
    from ais_follow.errors import ConfigError
    from ais_follow.rl import jax_backend as jb

    state = jb.init_seed(SMALL, 0)
    folder = tmp_path / "step_000000001"
    jb.save_checkpoint(state, folder, {"step": 1})
    restored, meta = jb.restore_checkpoint(SMALL, 0, folder)
    assert meta["step"] == 1
    assert jax.tree_util.tree_structure(restored) == jax.tree_util.tree_structure(state)
    arrays = dict(np.load(folder / "state.npz"))
    floating = next(k for k, v in arrays.items() if np.issubdtype(v.dtype, np.floating) and v.size)
    arrays[floating] = np.full_like(arrays[floating], np.nan)
    np.savez(folder / "state.npz", **arrays)
    with pytest.raises(ConfigError, match="non-finite"):
        jb.restore_checkpoint(SMALL, 0, folder)
    (folder / "state.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ConfigError, match="step_000000001: checkpoint cannot be restored"):
        jb.restore_checkpoint(SMALL, 0, folder)
    (folder / "state.json").write_text("{not json")
    with pytest.raises(ConfigError, match="checkpoint cannot be restored"):
        jb.restore_checkpoint(SMALL, 0, folder)


def test_the_compiled_step_learns_from_the_power_rate_term() -> None:
    """The replay's reward of one step, with and without the term, differs by the term."""
    plain = replace(SMALL, shaping=ShapingConfig(reward_scale=100.0))
    rated = replace(
        SMALL,
        shaping=ShapingConfig(
            reward_scale=100.0, power_rate_limit_w_s=100.0, power_rate_penalty=3.0
        ),
    )
    state = jt.init_seed(plain, 7)
    after = {
        name: jax.jit(jt.train_step, static_argnums=0)(c, state)
        for name, c in (("plain", plain), ("rated", rated))
    }
    obs_size = state.obs.shape[0]
    reward = {name: float(s.replay.rows[0, 2 * obs_size + 1]) for name, s in after.items()}
    rate = float((after["plain"].env.power_w[0] - state.env.power_w[0]) / plain.env.dt_s)
    penalty = 3.0 * min(max((abs(rate) - 100.0) / 100.0, 0.0), 1.0)
    assert penalty > 0  # a random first action changes the power by far more than 100 W/s
    assert reward["plain"] - reward["rated"] == pytest.approx(penalty, rel=1e-5)
