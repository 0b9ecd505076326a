"""The launcher's bus recorder: every frame into a python-can log writer, and an exact
account of what it could not keep.

Why a dedicated thread and not ``can.Notifier``: a Notifier stops for good when one listener
raises (one odd status frame once stopped ``bus.log`` while the run went on), and the
launcher used to stop it 0.2 s after the nodes ended, throwing away every frame still
queued in the socket; under load (lockstep runs as fast as the CPU allows) that queue was
seconds long, and the kernel dropped more once its default 208 kB receive buffer filled.
Here: a large receive buffer, a thread that drains until the socket is empty, each frame's
handling isolated, and losses counted three ways: frames the kernel dropped on our socket
(``/proc/net/udp*`` ``drops``, exact for udp_multicast), receive errors, and frames the
writer could not write.  Datagrams that are no CAN frame at all are counted apart.
Alive-counter gaps per message are reported too (they also count frames never sent, e.g.
the plant's injected drops, and a gap of 16 frames looks like none).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from uwarm_common.codec import Codec
from uwarm_common.sockets import KernelDrops, grow_receive_buffer, socket_of

LOG_SUFFIX = {"candump": ".log", "asc": ".asc", "blf": ".blf", "csv": ".csv"}
RCVBUF_BYTES = 32 * 1024 * 1024  # asked for; the kernel caps it (net.core.rmem_max)
# SCHED_FIFO below both nodes (controller 80, plant 70): at the plant's own priority a
# recorder draining a burst of frames can hold the plant's CPU until it blocks (FIFO peers do
# not preempt each other); above every normal task, so the log still keeps up
RECORDER_PRIORITY = 60
DRAIN_IDLE_S = 0.2  # the socket is empty when nothing came for this long after the stop
DRAIN_LIMIT_S = 30.0


def log_path(run_dir: Path, fmt: str) -> Path:
    return run_dir / f"bus{LOG_SUFFIX[fmt]}"


def make_writer(path: Path, max_bytes: int | None) -> can.Listener:
    """python-can's own writers: the format from the suffix, rotation by size if asked."""
    if max_bytes:
        return can.SizedRotatingLogger(str(path), max_bytes=max_bytes)
    return can.Logger(str(path))


class BusRecorder:
    """Receives on ``bus`` in its own thread; every frame goes to ``writer`` and to each
    ``listener`` (a callable); ``stop()`` drains the socket before returning."""

    def __init__(self, bus: can.BusABC, codec: Codec, writer: can.Listener,
                 listeners: list[Callable[[can.Message], None]]) -> None:
        self.bus = bus
        self.writer = writer
        self.listeners = listeners
        self.received = 0
        self.recv_errors = 0
        self.write_errors = 0
        self.listener_errors = 0
        self.first_errors: list[str] = []
        self.priority = "default"
        self._counters = {m.frame_id: (m, [0.0] * len(m.signal_names), [-1, 0])
                          for m in codec.messages.values() if m.counter_index is not None}
        self._stop = threading.Event()
        self._sock = socket_of(bus)
        self.rcvbuf_bytes = grow_receive_buffer(self._sock, RCVBUF_BYTES)
        self._kernel = KernelDrops(bus)
        self._drops_at_end: int | None = None
        self._thread = threading.Thread(target=self._run, name="bus-recorder", daemon=True)

    # -------------------------------------------------------------- set-up
    def _raise_priority(self) -> None:
        tid = threading.get_native_id()
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(RECORDER_PRIORITY))
            self.priority = f"SCHED_FIFO {RECORDER_PRIORITY}"
            return
        except (OSError, AttributeError):
            pass
        try:
            os.setpriority(os.PRIO_PROCESS, tid, -10)
            self.priority = "nice -10"
        except OSError:
            self.priority = "default (no CAP_SYS_NICE)"

    # -------------------------------------------------------------- the thread
    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        self._raise_priority()
        idle_since: float | None = None
        give_up = float("inf")
        while True:
            if self._stop.is_set() and give_up == float("inf"):
                give_up = time.monotonic() + DRAIN_LIMIT_S
            try:
                msg = self.bus.recv(0.05)
            except Exception as exc:  # an undecodable datagram, a bus error: count, go on
                self.recv_errors += 1
                self._note(f"receive: {type(exc).__name__}: {exc}")
                if self.recv_errors > 1000 and self.received == 0:
                    return  # the bus is gone, not one odd frame
                continue
            now = time.monotonic()
            if msg is None:
                if self._stop.is_set():
                    idle_since = idle_since or now
                    if now - idle_since >= DRAIN_IDLE_S or now > give_up:
                        return
                continue
            idle_since = None
            self.received += 1
            self._count_gap(msg)
            for listener in self.listeners:
                try:
                    listener(msg)
                except Exception as exc:
                    self.listener_errors += 1
                    self._note(f"monitor: {type(exc).__name__}: {exc}")
            try:
                self.writer.on_message_received(msg)
            except Exception as exc:  # ENOSPC, EIO: the frame is lost to the log, say so
                self.write_errors += 1
                self._note(f"write: {type(exc).__name__}: {exc}")

    def _note(self, text: str) -> None:
        if len(self.first_errors) < 5:
            self.first_errors.append(text)

    def _count_gap(self, msg: can.Message) -> None:
        entry = self._counters.get(msg.arbitration_id)
        if entry is None or msg.is_error_frame or msg.is_remote_frame:
            return
        codec, scratch, state = entry
        if len(msg.data) != codec.length:
            return
        # the alive counter as sent (bound streams' CRC needs the sender's epoch: not checked
        # here, the recorder only counts what the log misses)
        counter = codec.wire_counter(msg.data)
        if state[0] >= 0:
            delta = (counter - state[0]) % codec.counter_modulus
            if delta > 1:
                state[1] += delta - 1
        state[0] = counter

    def stop(self) -> None:
        """Stop after the socket is drained (bounded), then close the writer."""
        self._stop.set()
        self._thread.join(DRAIN_LIMIT_S + 5.0)
        self._drops_at_end = self._kernel.since_start()  # before the bus (its socket) closes
        try:
            self.writer.stop()
        except Exception as exc:
            self.write_errors += 1
            self._note(f"close: {type(exc).__name__}: {exc}")

    # -------------------------------------------------------------- the account
    def report(self) -> dict[str, Any]:
        socket_drops = self._drops_at_end
        lost = self.recv_errors + self.write_errors + (socket_drops or 0)
        return {
            "frames_logged": self.received - self.write_errors,
            "lost": lost,
            "socket_drops": socket_drops,  # None: this interface cannot tell
            "receive_errors": self.recv_errors,
            # datagrams on the group that are no CAN frame at all (nothing to log)
            "undecodable": int(getattr(self.bus, "undecodable", 0)),
            "write_errors": self.write_errors,
            "monitor_errors": self.listener_errors,
            "counter_gaps": {e[0].name: e[2][1] for e in self._counters.values() if e[2][1]},
            "receive_buffer_bytes": self.rcvbuf_bytes,
            "thread_priority": self.priority,
            "first_errors": self.first_errors,
            "complete": lost == 0 and not self._thread.is_alive(),
        }


def messages_in_stamp_order(path: str | Path) -> list[can.Message]:
    """A log's frames in the order of their receive stamps.  On loopback (the isolated bus)
    a frame from a vCPU the host stopped for a moment can be delivered after a later one
    (seen: a feedback frame logged after the torque frame that answered it); the stamps,
    taken as each went into the stack, keep cause before effect."""
    with can.LogReader(str(path)) as reader:
        return sorted(reader, key=lambda m: m.timestamp)

