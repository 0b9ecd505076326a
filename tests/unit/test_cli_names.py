"""One option name per idea across the commands (the old names kept, hidden), and commands
that say where they wrote (issue 26, finding 10)."""

from __future__ import annotations

import subprocess
import sys

from controller.cli import build_parser as controller_parser
from plant_emulator.cli import build_parser as plant_parser
from uwarm_hil.cli import build_parser

HIL = [sys.executable, "-m", "uwarm_hil.cli"]


def test_the_nodes_take_out_for_the_run_folder_and_keep_run_dir_hidden() -> None:
    for parser in (controller_parser(), plant_parser()):
        assert parser.parse_args(["--out", "a"]).run_dir == "a"
        assert parser.parse_args(["--run-dir", "b"]).run_dir == "b"
        assert "--run-dir" not in parser.format_help() and "--out RUN_DIR" in parser.format_help()


def test_pareto_names_the_plant_model_as_run_does_and_keeps_plant_hidden() -> None:
    parser = build_parser("pareto")
    assert parser.parse_args(["pareto", "--model", "cylinder"]).plant == "cylinder"
    assert parser.parse_args(["pareto", "--plant", "cylinder"]).plant == "cylinder"
    help_text = subprocess.run([*HIL, "pareto", "--help"], capture_output=True, text=True,
                               timeout=60).stdout
    assert "--model" in help_text and "--plant" not in help_text


def test_run_s_interface_help_says_it_never_follows_python_can_s_configuration() -> None:
    help_text = " ".join(subprocess.run([*HIL, "run", "--help"], capture_output=True,
                                        text=True, timeout=60).stdout.split())
    assert "fall back to reading from configuration files" not in help_text
    assert "never falls back to ~/.canrc or $CAN_INTERFACE" in help_text


def test_replay_says_where_it_wrote(tmp_path) -> None:
    log = tmp_path / "bus.log"
    log.write_text("(1700000000.000000) vcan0 123#0011\n(1700000000.001000) vcan0 124#00\n")
    out = tmp_path / "replayed"
    r = subprocess.run([*HIL, "replay", str(log), "--out", str(out)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"wrote {out}/replay.json, replay_feedback.csv and replay_torque.csv" in r.stderr
    assert (out / "replay.json").is_file()
