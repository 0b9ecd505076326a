"""``uwarm-hil operator``: the OPERATOR node's side of the contract (OPERATOR_COMMAND)."""

from __future__ import annotations

import argparse

import can

from uwarm_common.bus import add_bus_arguments
from uwarm_common.cli_support import COUNT, add_version, open_bus_or_exit
from uwarm_common.codec import Codec, Transmitter, load_codec
from uwarm_common.protocol import LAW_IDS, LawId, OpCommand


class OperatorLink:
    def __init__(self, bus: can.BusABC, codec: Codec) -> None:
        self.bus = bus
        self.tx = Transmitter(codec["OPERATOR_COMMAND"])
        self.i_cmd = self.tx.codec.index("OpCmd_Command")
        self.i_law = self.tx.codec.index("OpCmd_Law")
        self.msg = can.Message(arbitration_id=self.tx.codec.frame_id, is_extended_id=False,
                               data=bytearray(self.tx.codec.length))

    def send(self, command: OpCommand, law: LawId = LawId.SMC) -> None:
        self.tx.values[self.i_cmd] = int(command)
        self.tx.values[self.i_law] = int(law)
        self.msg.data[:] = self.tx.pack()
        self.bus.send(self.msg)


COMMANDS = {c.name.lower().replace("_", "-"): c for c in OpCommand if c != OpCommand.NONE}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("operator", help="send an OPERATOR_COMMAND (enable, estop, law, ...)",
                       description="The OPERATOR node: one E2E-protected OPERATOR_COMMAND frame.")
    add_version(p)
    add_bus_arguments(p)
    p.add_argument("command", choices=sorted(COMMANDS))
    p.add_argument("--law", choices=sorted(LAW_IDS), default="smc",
                   help="for select-law (the controller accepts it outside ACTIVE only)")
    p.add_argument("--repeat", type=COUNT, default=1, help="send it this many times (new counter "
                                                         "each; for lossy buses)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    codec = load_codec()
    bus = open_bus_or_exit(args)
    try:
        link = OperatorLink(bus, codec)
        for _ in range(args.repeat):
            link.send(COMMANDS[args.command], LAW_IDS[args.law])
    finally:
        bus.shutdown()
    print(f"sent {args.command}" + (f" {args.law}" if args.command == "select-law" else ""))
    return 0
