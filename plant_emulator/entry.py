"""The ``uwarm-plant`` console script (plant_emulator.cli imported inside a Ctrl-C guard)."""

from __future__ import annotations

from uwarm_common.cli_base import guarded_main


def main() -> int:
    return guarded_main("uwarm-plant", "plant_emulator.cli")
