"""Bad configuration is one clear error naming file and key, exit 2, before any frame."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from controller.config import ControllerConfig, load_controller_config
from plant_emulator.node import PlantNodeConfig
from uwarm_common.config import ConfigError, build, load_toml
from uwarm_common.data_files import data_path

ROOT = Path(__file__).resolve().parents[2]


def test_example_configs_load_and_equal_the_defaults() -> None:
    assert load_controller_config(data_path("controller.example.toml")) == ControllerConfig()
    plant = build(PlantNodeConfig, load_toml(data_path("plant.example.toml")), source="plant")
    assert plant == PlantNodeConfig()


@pytest.mark.parametrize("text, match", [
    ("rate_hz = 1000.0\nbogus = 1\n", r"unknown key\(s\) 'bogus'"),
    ("rate_hz = 'fast'\n", r"rate_hz = 'fast'; expected a number"),
    ("[law]\nlaw = 'pid'\n", r"\[law\] law = 'pid': expected one of smc"),
    ("[law]\nlam = [1.0]\n", r"law.lam = \[1.0\]; expected an array of 2"),
    ("[law]\nn1 = [-1.0, 1.0]\n", r"\[law\] n1 = \[-1.0, 1.0\]: expected finite values >= 0"),
    ("rate_hz = 5.0\n", r"rate_hz = 5.0: expected 10..10000"),
    ("[nominal]\nm1 = 0.0\n", r"ArmParams.m1 must be finite and > 0"),
    ("rate_hz = \n", r"not valid TOML"),
])
def test_bad_controller_config_is_one_clear_error(tmp_path, text, match) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_controller_config(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("script", ["controller.cli", "plant_emulator.cli"])
def test_cli_exits_2_on_bad_config_before_opening_a_bus(tmp_path, script) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("nonsense_key = 3\n")
    r = subprocess.run([sys.executable, "-m", script, "--config", str(path), "-i", "virtual"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "nonsense_key" in r.stderr and str(path) in r.stderr


def test_cli_exits_2_on_dbc_missing_a_required_signal(tmp_path) -> None:
    dbc = (ROOT / "dbc" / "uwarm.dbc").read_text().replace("TorqueCmd_Enable", "TorqueCmd_On")
    path = tmp_path / "broken.dbc"
    path.write_text(dbc)
    r = subprocess.run([sys.executable, "-m", "controller.cli", "--dbc", str(path), "-i",
                        "virtual"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "TorqueCmd_Enable" in r.stderr


@pytest.mark.parametrize("script", ["uwarm-controller", "uwarm-plant", "uwarm-hil"])
def test_console_scripts_answer_help(script) -> None:
    exe = Path(sys.executable).parent / script
    r = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "usage:" in r.stdout
    if script != "uwarm-hil":
        assert "--interface" in r.stdout and "--channel" in r.stdout  # python-can's flags
