"""``uwarm-hil run`` hands its nodes every python-can bus flag it was given, and the demo's
bus comes from the command line only."""

from __future__ import annotations

import argparse

import pytest

from uwarm_common.bus import add_bus_arguments, bus_flags, config_from_namespace
from uwarm_hil.cli import build_parser
from uwarm_hil.launch.bus_policy import Refused, demo_bus
from uwarm_hil.launch.children import child_commands


def _bus_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_bus_arguments(p)
    return p


@pytest.mark.parametrize("argv", [
    ["-i", "socketcan", "-c", "vcan0", "-b", "500000"],
    ["-i", "socketcan", "-c", "vcan0", "--fd", "--data-bitrate", "2000000"],
    ["-i", "kvaser", "-c", "0", "--timing", "f_clock=8000000", "brp=2", "tseg1=5", "tseg2=2",
     "sjw=2", "nof_samples=1"],
    ["-i", "udp_multicast", "--bus-kwargs", "port=43999", "receive_own_messages=True"],
])
def test_bus_flags_reproduce_the_config(argv) -> None:
    cfg = config_from_namespace(_bus_parser().parse_args(argv))
    assert config_from_namespace(_bus_parser().parse_args(bus_flags(cfg))) == cfg


def test_run_gives_both_nodes_all_bus_flags(tmp_path) -> None:
    argv = ["run", "-i", "socketcan", "-c", "vcan0", "--fd", "--data-bitrate", "2000000",
            "--bus-kwargs", "receive_own_messages=True"]
    args = build_parser().parse_args(argv)
    bus = demo_bus(args)
    assert bus is not None
    ctrl, plant = child_commands(args, bus, tmp_path)
    for child in (ctrl, plant):
        cfg = config_from_namespace(_bus_parser().parse_known_args(child)[0])
        assert cfg == {"interface": "socketcan", "channel": "vcan0", "fd": True,
                       "data_bitrate": 2000000, "receive_own_messages": True}


def test_demo_refuses_virtual_and_a_channel_without_interface() -> None:
    for argv, words in ((["run", "-i", "virtual"], "threads of one process"),
                        (["run", "-c", "can0"], "without -i/--interface"),
                        (["run", "-i", "socketcan"], "without -c/--channel")):
        with pytest.raises(Refused, match=words):
            demo_bus(build_parser().parse_args(argv))


@pytest.mark.parametrize(("extra", "configs", "expected"), [
    ([], {}, (50, 50.0)),  # nothing given: the demo's loosened limits, said so
    (["--feedback-timeout", "3", "--watchdog-ms", "20"], {}, (3, 20.0)),
    ([], {"c.toml": "feedback_timeout_periods = 3\n", "p.toml": "watchdog_ms = 20.0\n"},
     (3, 20.0)),  # stricter limits in the nodes' configs are the limits used
    (["--feedback-timeout", "7"], {"c.toml": "feedback_timeout_periods = 3\n"}, (7, 50.0)),
])
def test_the_limits_given_are_the_limits_a_run_uses(tmp_path, extra, configs, expected) -> None:
    from uwarm_hil.launch.children import check_children, limits_line

    for name, text in configs.items():
        (tmp_path / name).write_text(text)
    cfg_flags = [*(["--controller-config", str(tmp_path / "c.toml")] if "c.toml" in configs
                   else []),
                 *(["--plant-config", str(tmp_path / "p.toml")] if "p.toml" in configs else [])]
    args = build_parser().parse_args(["run", "-i", "socketcan", "-c", "vcan0", *extra,
                                      *cfg_flags])
    ctrl, plant = child_commands(args, demo_bus(args), tmp_path)
    limits = check_children(ctrl, plant)  # configured exactly as the nodes will be
    assert (limits["feedback_timeout_periods"], limits["watchdog_ms"]) == expected
    line = limits_line(limits)
    assert ("the nodes' defaults" in line) == (expected == (3, 20.0))
    assert ("looser" in line) == (expected != (3, 20.0))


def test_cia402_controller_waits_for_the_drives_as_long_as_the_launcher_waits(tmp_path) -> None:
    """The launcher starts the drives after the controller is on the bus: the controller's
    wait for their first heartbeat is the launcher's --startup-timeout (in the emulated vcan
    guest the drives' process took more than the controller's own 30 s to start)."""
    from controller.cli import build_parser as controller_parser

    args = build_parser().parse_args(["run", "--profile", "cia402", "--startup-timeout", "300"])
    ctrl, plant = child_commands(args, {"interface": "socketcan", "channel": "vcan0"}, tmp_path)
    assert controller_parser().parse_args(ctrl).boot_timeout == 300.0
    assert "--boot-timeout" not in plant
    args = build_parser().parse_args(["run", "--startup-timeout", "300"])
    assert "--boot-timeout" not in child_commands(args, {"interface": "socketcan",
                                                         "channel": "vcan0"}, tmp_path)[0]


@pytest.mark.parametrize("flags, config_law, config_model, law, model, passed", [
    ([], "sm_pidfc_fixed", "paper", "sm_pidfc_fixed", "paper", False),  # the configs decide
    (["--law", "smc", "--model", "cylinder"], "sm_pidfc_fixed", "paper", "smc", "cylinder",
     True),  # a flag given wins, and is passed on
    ([], None, None, "sm_pidfc_exp", "cylinder", True),  # neither: the demo's defaults
])
def test_a_config_s_law_and_model_are_not_overridden_by_the_launcher_s_defaults(
        tmp_path, flags, config_law, config_model, law, model, passed) -> None:
    """Issue 25's helper ran a config with law = "sm_pidfc_fixed" and got the exp law: the
    launcher passed its own default --law over it."""
    from uwarm_hil.launch.children import check_children, resolve_law_and_model

    c, p = tmp_path / "c.toml", tmp_path / "p.toml"
    c.write_text(f'[law]\nlaw = "{config_law}"\n' if config_law else "")
    p.write_text(f'[plant]\nmodel = "{config_model}"\n' if config_model else "")
    args = build_parser().parse_args(["run", "-i", "socketcan", "-c", "vcan0", *flags,
                                      "--controller-config", str(c), "--plant-config", str(p)])
    resolve_law_and_model(args)
    assert (args.law, args.model) == (law, model)
    ctrl, plant = child_commands(args, demo_bus(args), tmp_path)
    assert ("--law" in ctrl, "--model" in plant) == (passed, passed)
    check_children(ctrl, plant)  # the nodes accept what they are given


def test_a_real_time_plant_makes_room_in_its_logs_for_the_run(tmp_path) -> None:
    """The plant runs until stopped, so its logs grew a chunk at a time inside the timed
    loop (~0.5 ms each); the launcher knows the run's length and tells it."""
    from plant_emulator.cli import build_parser as plant_parser
    from plant_emulator.cli import configure
    from plant_emulator.node import PlantNode
    from uwarm_common.bus import open_bus
    from uwarm_common.codec import load_codec
    from uwarm_common.runlog import CHUNK_ROWS

    args = build_parser().parse_args(["run", "--duration", "12"])
    _, plant = child_commands(args, {"interface": "virtual", "channel": "x"}, tmp_path)
    i = plant.index("--log-room-s")
    assert float(plant[i + 1]) == 12 + 5.0
    lockstep = build_parser().parse_args(["run", "--duration", "12", "--lockstep"])
    assert "--log-room-s" not in child_commands(lockstep, {"interface": "virtual",
                                                           "channel": "x"}, tmp_path)[1]
    cfg = configure(plant_parser().parse_args(["--log-room-s", "17", "--no-realtime"]))
    bus = open_bus({"interface": "virtual", "channel": "room"})
    try:
        node = PlantNode(cfg, bus, load_codec(), run_dir=tmp_path / "p")
        rows = 17 * 1000  # 1 kHz
        assert node.logs.trace.capacity >= rows and node.logs.latency.capacity >= rows
        assert node.logs.trace.capacity < rows + CHUNK_ROWS
    finally:
        bus.shutdown()
