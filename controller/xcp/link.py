"""The XCP slave in the controller node: frames in and out, the cycle-boundary hook.

The hardware routes frames on the two XCP IDs here (``ControllerHardware.route``); commands
wait in a bounded queue.  ``cycle`` runs in the cycle, after the torque frame went out, and
only samples: the measurement block is filled and the DAQ lists due copy their entries
into their DTOs (a few byte copies, nothing sent, nothing allocated).  The bus work is in
the idle part of the cycle: ``after`` (real time, the runner's ``after``, where the status
frames go) and ``idle`` (lockstep, before and between the waits for feedback) send the
sampled DTOs, each through a frame built when its list started, then answer the queued
commands and apply a calibration that passed the slave's checks (both joints, every
parameter of one transfer, by swapping references to objects built just before: the law
never sees half of a change), so the next cycle runs with it.  Every change is one line of
``xcp_changes.csv`` (time, the first cycle that runs with it, parameter, old, new, state),
written and flushed when it is applied.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import can

from controller.core import AlphaBetaVelocity, ModelAidedVelocity
from controller.xcp.a2l import a2l_text
from controller.xcp.daq import EVENT_PERIODS_MS, frame_bits_worst_case
from controller.xcp.memory import MEASUREMENT_LAYOUT
from controller.xcp.slave import Staged, XcpSlave
from uwarm_common.codec import Codec
from uwarm_common.config import ConfigError
from uwarm_common.protocol import State

if TYPE_CHECKING:
    from controller.hardware import ControllerHardware
    from controller.node import ControllerNode

DEFAULT_IDS = (0x7E0, 0x7E1)  # master -> slave, slave -> master
BUS_BITRATE = 1_000_000  # the project's CAN (uwarm-hil busload: 37.8 % cyclic load there)
# DAQ may take the bus up to this share, on top of the DBC's cyclic frames.  XCP's IDs are
# the bus's lowest priority, so a DAQ frame delays a torque frame by one frame at most
# (arbitration); the budget keeps room for the event frames and retries.
BUS_BUDGET = 0.8
QUEUE = 64  # commands waiting for the next boundary (a block is at most 32)
CHANGES_FILE = "xcp_changes.csv"
A2L_NAME = "uwarm"


def cyclic_bits_per_s(codec: Codec) -> float:
    """Worst-case bits/s of the DBC's cyclic frames (FD frames counted as classic frames of
    their length: more than they take, never less)."""
    return sum(frame_bits_worst_case(m.length) * 1000.0 / m.cycle_time
               for m in codec.database.messages if m.cycle_time)


def attach(node: ControllerNode, codec: Codec, ids: tuple[int, int],
           run_dir: str | Path | None) -> XcpLink:
    """``--xcp``: the slave on the node's DBC-profile hardware (ConfigError if it cannot)."""
    from controller.hardware import ControllerHardware

    if not isinstance(node.hw, ControllerHardware):
        raise ConfigError("--xcp: only with the dbc profile's hardware")
    link = XcpLink(node, node.hw, codec, ids, run_dir, cyclic_bits_per_s(codec),
                   BUS_BUDGET * BUS_BITRATE)
    node.xcp = link
    return link


def check_ids(codec: Codec, ids: tuple[int, int]) -> None:
    """The XCP IDs must be free in the DBC (and distinct, 11-bit)."""
    rx, tx = ids
    if rx == tx or not all(0 <= i <= 0x7FF for i in ids):
        raise ConfigError(f"--xcp-ids 0x{rx:X},0x{tx:X}: two different 11-bit IDs expected")
    for m in codec.database.messages:
        if m.frame_id in ids:
            raise ConfigError(f"--xcp: CAN ID 0x{m.frame_id:X} is the DBC's {m.name}; choose "
                              "free IDs with --xcp-ids")


class XcpLink:
    def __init__(self, node: ControllerNode, hw: ControllerHardware, codec: Codec,
                 ids: tuple[int, int] = DEFAULT_IDS, run_dir: str | Path | None = None,
                 bus_bits_per_s: float = 0.0, budget_bits_per_s: float = 500_000.0) -> None:
        check_ids(codec, ids)
        self.node = node
        self.rx_id, self.tx_id = ids
        cfg = node.cfg
        self.slave = XcpSlave(cfg, key=_key(cfg.key_file), a2l=a2l_text(cfg, ids).encode(),
                              a2l_name=A2L_NAME, active=self._active, refresh=self.refresh,
                              seed=os.urandom, bus_bits_per_s=bus_bits_per_s,
                              budget_bits_per_s=budget_bits_per_s)
        self.queue: deque[bytes] = deque()
        self.overflow = 0
        self.echo = 0
        self.responses = 0
        self.applied = 0
        self.changes = 0
        self.last_cycle = 0
        self.every_10ms = max(1, round(EVENT_PERIODS_MS[1] * 1e-3 * cfg.rate_hz))
        self._tx = can.Message(arbitration_id=self.tx_id, is_extended_id=False,
                               data=bytearray(8))
        self.send = hw.route((self.rx_id, self.tx_id), self.receive)
        self.sender = hw.port.sender
        self.slave.daq.framer = self._framer
        self.log: TextIO | None = None
        if run_dir is not None:
            self.log = (Path(run_dir) / CHANGES_FILE).open("w", encoding="utf-8")
            self.log.write("t_s,first_cycle,parameter,old,new,state\n")
            self.log.flush()

    # ------------------------------------------------------------------ frames in
    def receive(self, msg: can.Message) -> int:
        """A frame on an XCP ID (from the hardware's drain); returns 1 if rejected."""
        if msg.arbitration_id == self.tx_id:
            self.echo += 1  # our own answer looped back (udp_multicast)
            return 0
        if len(self.queue) >= QUEUE:
            self.overflow += 1
            return 1
        self.queue.append(bytes(msg.data))
        return 0

    # ------------------------------------------------------------------ the boundary
    def cycle(self) -> None:
        """In the cycle, the torque frame out: the events' samples, nothing sent."""
        self.last_cycle = cycles = self.node.runner.cycles  # whose values are measured
        daq = self.slave.daq
        if daq.live:
            self.refresh()
            # the events' time: this cycle's wake-up (what its values were read after), on
            # the node's clock, as GET_DAQ_CLOCK answers
            wake_us = int(self.node.cycle_row.wake_ns) // 1000
            daq.sample(0, wake_us)
            if cycles % self.every_10ms == 0:
                daq.sample(1, wake_us)

    def after(self) -> None:
        """Real time, the idle part of the cycle (the runner's ``after``): the DTOs sampled,
        then the commands; what is applied runs from the next cycle."""
        self.slave.daq.flush()
        if self.queue:
            self._serve(self.node.runner.cycles + 1)

    def idle(self) -> None:
        """Lockstep, before and between the waits for feedback: the same (the cycle that
        ran is counted already)."""
        self.slave.daq.flush()
        if self.queue:
            self._serve(self.node.runner.cycles)

    def _serve(self, next_cycle: int) -> None:
        """``next_cycle``: the index of the first cycle that runs with what is applied."""
        now_us = self.node.clock() // 1000
        while self.queue:
            for r in self.slave.handle(self.queue.popleft(), now_us):
                self._emit(r)
        staged = self.slave.take_staged()
        if staged is not None:
            self._apply(staged, next_cycle)

    def _framer(self, buf: bytearray) -> Callable[[], object]:
        """A DTO's frame over its buffer, and its sender (udp_multicast: the datagram from a
        template, not python-can's pack).  python-can keeps a bytearray as the frame's data,
        so what ``sample`` copies in is what goes out."""
        msg = can.Message(arbitration_id=self.tx_id, is_extended_id=False, data=buf)
        send = self.sender(msg)
        if msg.data is buf:
            return send
        data = msg.data  # a python-can that copied it: the sample goes in at each send

        def copy_and_send() -> object:
            data[:] = buf
            return send()
        return copy_and_send

    def _emit(self, data: bytes | bytearray) -> None:
        msg = self._tx
        msg.data = data if isinstance(data, bytearray) else bytearray(data)
        msg.dlc = len(data)
        self.send(msg)
        self.responses += 1

    # ------------------------------------------------------------------ calibration
    def _active(self) -> bool:
        return self.node.sup.state == State.ACTIVE

    def _apply(self, staged: Staged, next_cycle: int) -> None:
        """Build everything the change needs, then swap references (nothing in between)."""
        node, core = self.node, self.node.core
        cfg = staged.config
        params = replace(cfg.law, law=core.law_params.law)  # the law running now
        velocity = None
        if any(c.path == "velocity_bandwidth_hz" for c, _ in staged.changes):
            velocity = _estimator(core.velocity, cfg.velocity_bandwidth_hz, core.period,
                                  core.ws.tau)
        core.use_params(params)  # the core's own cycle-boundary swap (same law: no reset)
        if velocity is not None:
            core.velocity = velocity
        self.applied += 1
        self.changes += len(staged.changes)
        if self.log is not None:
            t = (node.clock() - node.origin_ns) * 1e-9
            state = node.sup.state.name
            for _, ch in staged.changes:
                self.log.write(f"{t:.6f},{next_cycle},{ch.name},{ch.old!r},"
                               f"{ch.new!r},{state}\n")
            self.log.flush()

    # ------------------------------------------------------------------ measurement
    def refresh(self) -> None:
        node = self.node
        core, ws = node.core, node.core.ws
        MEASUREMENT_LAYOUT.pack_into(
            self.slave.measurements, 0, self.last_cycle & 0xFFFFFFFF, int(node.sup.state),
            core.q[0], core.q[1], core.qd[0], core.qd[1], core.ref[0], core.ref[1],
            ws.e[0], ws.e[1], ws.s[0], ws.s[1], ws.kfuzz[0], ws.kfuzz[1],
            node.torque1, node.torque2, _finite(node.cycle_row.lateness_us))

    # ------------------------------------------------------------------ results
    def close(self) -> None:
        if self.log is not None:
            self.log.close()
            self.log = None

    def summary(self) -> dict[str, Any]:
        s = self.slave
        return {"ids": [self.rx_id, self.tx_id], "commands": s.commands,
                "responses": self.responses, "refusals": s.refusals,
                "last_refusal": s.last_refusal, "calibrations_applied": self.applied,
                "parameter_changes": self.changes, "daq_samples": s.daq.samples,
                "queue_overflow": self.overflow, "own_echo": self.echo,
                "unlock_possible": s.key is not None}


def _finite(v: float) -> float:
    return v if v == v else 0.0


def _key(path: str) -> bytes | None:
    from uwarm_common.secoc import operator_key

    return operator_key(path)


def _estimator(old: AlphaBetaVelocity | ModelAidedVelocity, bandwidth_hz: float,
               period: float, torque: list[float]) -> AlphaBetaVelocity | ModelAidedVelocity:
    """The same estimator at a new bandwidth, carrying on from the old one's state."""
    new: AlphaBetaVelocity | ModelAidedVelocity
    if isinstance(old, ModelAidedVelocity):
        new = ModelAidedVelocity(old.nominal, bandwidth_hz, period, torque)
        new.bias[:] = old.bias
        new.older[:] = old.older
        new.samples = len(new.schedule)  # past any start-up schedule
    else:
        new = AlphaBetaVelocity(bandwidth_hz, period)
    new.position[:] = old.position
    new.velocity[:] = old.velocity
    new.started = old.started
    return new
