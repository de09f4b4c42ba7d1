"""The command line as a user meets it: startup, help texts, config files, defaults."""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pandas as pd
import pytest
from aisfollow_cli.main import app
from typer.testing import CliRunner

from ais_follow.resources import SHIPPED_POLICY, bundled

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = (
    "ingest",
    "extract",
    "fit-reward",
    "synth",
    "train",
    "export-onnx",
    "validate",
    "select",
    "targets",
    "pass-chance",
)
HEAVY = ("pandas", "scipy", "pyarrow", "torch", "stable_baselines3", "dask", "jax")
runner = CliRunner()


def _flat(text: str) -> str:
    """Help output with the panel borders and line breaks folded away."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


def test_help_imports_no_heavy_library() -> None:
    code = (
        "import json, sys\n"
        "from aisfollow_cli.main import app\n"
        "try:\n    app(['--help'])\nexcept SystemExit:\n    pass\n"
        "try:\n    app(['extract', '--help'])\nexcept SystemExit:\n    pass\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    modules = set(json.loads(done.stdout.strip().splitlines()[-1]))
    loaded = sorted(m for m in modules if m.split(".")[0] in HEAVY)
    assert loaded == []
    assert "ais_follow.sim.simulator" not in modules  # registration does not load the env


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_help_with_an_example(command: str) -> None:
    result = runner.invoke(app, [command, "--help"], terminal_width=100)
    assert result.exit_code == 0, result.output
    text = _flat(result.output)
    assert "Example" in text
    assert f"aisfollow {command}" in text
    assert "<bool>" not in text  # flags take no value
    assert str(ROOT) not in text  # defaults shown as bundled names, not this machine's paths
    # each command's page in docs/, named by its help, that shows the command
    assert f"docs/{command}.md" in text
    page = (ROOT / "docs" / f"{command}.md").read_text()
    assert page.startswith(f"# `aisfollow {command}`")


def test_every_command_is_in_the_list_the_help_tests_check() -> None:
    registered = {c.name for c in app.registered_commands}
    assert registered == set(COMMANDS)


def test_format_choices_and_defaults_are_shown_in_full() -> None:
    text = _flat(runner.invoke(app, ["ingest", "--help"], terminal_width=80).output)
    assert "auto, nmea, dma, marinecadastre, csv, parquet" in text
    text = _flat(runner.invoke(app, ["extract", "--help"], terminal_width=80).output)
    assert "Default: the bundled Middle Rhine sample." in text
    assert "…" not in text  # nothing cut off at 80 columns
    assert "[default: 0.2]" in text  # from ExtractConfig, stated there once
    text = _flat(runner.invoke(app, ["export-onnx", "--help"], terminal_width=80).output)
    assert "the policy's own input size" in text


def test_python_m_and_env_registration_by_import() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "ais_follow", "--help"], capture_output=True, text=True, cwd="/"
    )
    assert done.returncode == 0, done.stderr
    assert "fit-reward" in done.stdout
    code = (
        "import sys, gymnasium, ais_follow\n"
        "assert 'ais_follow.sim.simulator' not in sys.modules\n"
        "env = gymnasium.make('aisfollow/VesselFollowing-v0')\n"
        "print(env.observation_space.shape)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "(7,)"


def test_extract_config_file_is_strict_and_options_override(tmp_path: Path) -> None:
    config = tmp_path / "extract.toml"
    config.write_text("max_gap_m = 2000.0\nmax_speed_dif_ms = 0.3\n")
    result = runner.invoke(
        app, ["extract", "x.parquet", "--out", "o.parquet", "--config", str(config)]
    )
    assert result.exit_code == 2
    assert str(config) in _flat(result.output)
    assert "max_speed_dif_ms" in result.output
    config.write_text("max_gap_m = nan\n")
    result = runner.invoke(
        app, ["extract", "x.parquet", "--out", "o.parquet", "--config", str(config)]
    )
    assert result.exit_code == 2
    assert "max_gap_m: expected a finite number" in _flat(result.output)


def test_extract_reads_its_config_and_the_command_line_wins(tmp_path: Path) -> None:
    tracks = ROOT / "sample_data" / "synthetic" / "ais.parquet"
    config = tmp_path / "extract.toml"
    config.write_text("max_gap_m = 1500.0\nmax_speed_diff_ms = 0.1\n")
    result = runner.invoke(
        app,
        [
            "extract",
            str(tracks),
            "--out",
            str(tmp_path / "ev.parquet"),
            "--report",
            str(tmp_path / "report.json"),
            "--config",
            str(config),
            "--max-speed-diff",
            "0.15",
            "--max-obstacle-gap",
            "0",
            "--event-bridge",
            "10",
            "--quiet",
        ],
    )
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["settings"]["max_gap_m"] == "1500.0"  # from the file
    assert report["settings"]["max_speed_diff_ms"] == "0.15"  # the command line wins
    assert report["settings"]["max_obstacle_gap_s"] == "0.0"
    assert report["settings"]["event_bridge_s"] == "10.0"
    assert report["dropped"]["follower_in_report_gap"] == 0  # nothing bridged
    assert report["median_report_interval_s"] > 0
    # fit-reward --fit chooses the law written
    events = str(tmp_path / "ev.parquet")
    for fit in ("plain", "cap_aware"):
        out = tmp_path / f"{fit}.toml"
        args = ["fit-reward", events, "--out", str(out), "--fit", fit, "--bootstrap", "0"]
        result = runner.invoke(app, [*args, "--quiet"])
        assert result.exit_code == 0, result.output
        block = tomllib.loads(out.read_text())["time_gap"]
        assert block["fit"] == fit
        assert block["mu"] == block[fit]["mu"]
    result = runner.invoke(app, ["fit-reward", events, "--out", str(out), "--fit", "best"])
    assert result.exit_code == 2
    assert "fit must be one of" in _flat(result.output)


def test_fit_reward_and_validate_configs_are_strict(tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    config.write_text("n_boott = 10\n")
    result = runner.invoke(
        app, ["fit-reward", "e.parquet", "--out", "r.toml", "--config", str(config)]
    )
    assert result.exit_code == 2
    assert "n_boott" in result.output
    config.write_text('episodes = "many"\n')
    result = runner.invoke(app, ["validate", "--out", str(tmp_path / "v"), "--config", str(config)])
    assert result.exit_code == 2
    assert "episodes: expected an integer" in _flat(result.output)
    config.write_text('scenarios = ["sine", "moon"]\n')
    result = runner.invoke(app, ["validate", "--out", str(tmp_path / "v"), "--config", str(config)])
    assert result.exit_code == 2
    assert "moon" in result.output


def test_fit_reward_has_no_beta_option() -> None:
    result = runner.invoke(app, ["fit-reward", "e.parquet", "--out", "r.toml", "--beta", "0.5"])
    assert result.exit_code == 2
    assert "No such option" in result.output


def test_readme_training_command_keeps_the_configs_beta(tmp_path: Path) -> None:
    """The README's `train --reward ... --config configs/safe_tgap.toml` trains with beta 0.5."""
    line = next(
        line
        for line in (ROOT / "README.md").read_text().splitlines()
        if "aisfollow train --reward" in line
    )
    args = shlex.split(line)[1:]  # drop .venv/bin/aisfollow
    reward = tmp_path / "reward.toml"
    reward.write_text("[time_gap]\nmu = 5.1\nsigma = 0.9\nt_max_s = 1000.0\n")
    args[args.index("--reward") + 1] = str(reward)
    args[args.index("--out") + 1] = str(tmp_path / "run")
    args[args.index("--seeds") + 1] = "0"  # one seed is enough to read the settings
    args += ["--steps", "200", "--quiet"]
    result = subprocess.run(
        [sys.executable, "-m", "ais_follow", *args], capture_output=True, text=True, cwd=ROOT
    )
    assert result.returncode == 0, result.stderr
    recorded = tomllib.loads((tmp_path / "run" / "config.toml").read_text())
    config_path = args[args.index("--config") + 1]
    expected_beta = tomllib.loads((ROOT / config_path).read_text())["env"]["reward"]["beta"]
    assert recorded["env"]["reward"]["beta"] == expected_beta == 0.5
    assert (recorded["env"]["reward"]["mu"], recorded["env"]["reward"]["sigma"]) == (5.1, 0.9)
    sources = recorded["reward_sources"]
    assert sources["mu"] == sources["sigma"] == str(reward)
    assert sources["beta"] == config_path
    policy = json.loads((tmp_path / "run" / "policy.json").read_text())
    assert policy["reward"]["beta"] == 0.5


def test_validate_a_policy_folder_without_config(tmp_path: Path) -> None:
    """A folder of policy.safetensors + policy.json describes itself (more than the study's 7
    inputs: the shipped policy's 10 include the coast gap and the leader's acceleration)."""
    folder = tmp_path / "policy"
    folder.mkdir()
    for name in ("policy.safetensors", "policy.json"):
        shutil.copy(bundled(SHIPPED_POLICY) / name, folder / name)
    described = json.loads((folder / "policy.json").read_text())
    assert len(described["observation"]["names"]) == described["layers"][0][1] == 10
    result = runner.invoke(
        app,
        [
            "validate",
            "--policy",
            str(folder),
            "--scenarios",
            "sine",
            "--controllers",
            "rl",
            "--out",
            str(tmp_path / "v"),
            "--quiet",
        ],
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "v" / "metrics.csv").exists()


@pytest.mark.parametrize(
    ("seeds", "message"),
    [("0,0", "seeds must differ"), ("1,-3", "seeds must be non-negative integers, got [-3]")],
)
def test_train_refuses_bad_seeds(tmp_path: Path, seeds: str, message: str) -> None:
    result = runner.invoke(
        app, ["train", "--seeds", seeds, "--steps", "10", "--out", str(tmp_path / "r"), "-q"]
    )
    assert result.exit_code == 2
    assert message in result.output
    assert not (tmp_path / "r").exists()


def test_synth_reads_its_realism_from_a_config(tmp_path: Path) -> None:
    config = tmp_path / "synth.toml"
    config.write_text(
        "[traffic]\nhours = 0.5\nvessels_per_day = 400.0\n\n[realism]\nno_dimensions_share = 0.5\n"
    )
    out = tmp_path / "bed"
    result = runner.invoke(
        app, ["synth", "--out", str(out), "--config", str(config), "--seed", "4", "--quiet"]
    )
    assert result.exit_code == 0, result.output
    settings = json.loads((out / "synth.json").read_text())["settings"]
    assert settings["traffic"]["seed"] == 4  # the command line wins
    assert settings["traffic"]["hours"] == 0.5  # from the file
    fleet = pd.read_parquet(out / "vessels.parquet")
    assert 0.3 < (~fleet["sends_dimensions"]).mean() < 0.7
    config.write_text("[realism]\nno_dimensions_share = 2.0\n")
    result = runner.invoke(app, ["synth", "--out", str(out), "--config", str(config)])
    assert result.exit_code == 2
    assert "no_dimensions_share must be in [0, 1]" in _flat(result.output)
