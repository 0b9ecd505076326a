"""``uwarm-hil run`` hands its nodes every python-can bus flag it was given, and the demo's
bus comes from the command line only."""

from __future__ import annotations

import argparse

import pytest

from uwarm_common.bus import add_bus_arguments, bus_flags, config_from_namespace
from uwarm_hil.cli import build_parser
from uwarm_hil.run import Refused, child_commands, demo_bus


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
