"""The ``uwarm-controller`` console script (controller.cli imported inside a Ctrl-C guard)."""

from __future__ import annotations

from uwarm_common.cli_base import guarded_main


def main() -> int:
    return guarded_main("uwarm-controller", "controller.cli")
