"""The OPERATOR node's side of the contract: sending OPERATOR_COMMAND frames."""

from __future__ import annotations

import can

from uwarm_common.codec import Codec, Transmitter
from uwarm_common.protocol import LawId, OpCommand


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
