"""What the vcan0 tests share: the bus as the test sees it, candump captures, processes.

Everything here waits on conditions (a frame on the bus, a line in a capture), never on a
fixed sleep: under an emulator (tools/vcan-vm) a process start takes seconds.
"""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from uwarm_common.codec import Codec, Status, load_codec
from uwarm_common.observer import StreamObserver
from uwarm_common.protocol import FaultReason, State
from uwarm_common.sockets import socket_drops

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent  # the venv's console scripts
WAIT_S = 300.0  # generous: the guest emulates every instruction on a shared host
RECEIVE_BUFFER = 8388608
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # Linux; Python does not name it
MARKER_ID = 0x7FF  # not in the DBC: the tests' own frames, left out of every comparison
CANDUMP_L = re.compile(r"^\((\d+\.\d{6})\) (\S+) ([0-9A-F]{3,8})#([0-9A-F]*)")
CANDUMP_TA = re.compile(r"^\s*\((\d+\.\d{6})\)\s+(\S+)\s+([0-9A-F]{3,8})\s+\[\d\]\s*([0-9A-F ]*)$")


@dataclass(frozen=True)
class Frame:
    """One frame as text: kernel timestamp, interface, ID and data, as candump prints them."""
    timestamp: str
    channel: str
    frame_id: int
    data: bytes


def read_candump(path: Path, pattern: re.Pattern[str] = CANDUMP_L) -> list[Frame]:
    """Frames of a candump capture (or a python-can bus.log), markers left out."""
    frames = []
    for line in path.read_text().splitlines():
        m = pattern.match(line)
        if m and int(m[3], 16) != MARKER_ID:
            frames.append(Frame(m[1], m[2], int(m[3], 16), bytes.fromhex(m[4])))
    return frames


def write_candump(frames: list[Frame], path: Path) -> Path:
    path.write_text("".join(f"({f.timestamp}) {f.channel} {f.frame_id:03X}#"
                            f"{f.data.hex().upper()}\n" for f in frames))
    return path


def decode(codec: Codec, frame_id: int, data: bytes) -> tuple[str, dict[str, float]] | None:
    """Name and physical values with the project codec; None for unknown IDs or a bad CRC."""
    msg = codec.by_id.get(frame_id)
    if msg is None:
        return None
    values = [0.0] * len(msg.signals)
    if msg.decode(data, values) != 0:
        return None
    return msg.name, dict(zip(msg.signal_names, values, strict=True))


class FrameDecoder:
    """``decode`` for a passive node that follows the bound cyclic streams: TORQUE_COMMAND
    and ENCODER_FEEDBACK are checked with their sender's epoch, learnt from the challenge
    frames (frames before the first one are counted in ``unsynced``)."""

    def __init__(self, codec: Codec) -> None:
        self.codec = codec
        self.streams = StreamObserver(codec)
        self.unsynced = 0

    def __call__(self, frame_id: int, data: bytes) -> tuple[str, dict[str, float]] | None:
        obs = self.streams
        if frame_id in (obs.feedback_id, obs.torque_id):
            rx = obs.rx_feedback if frame_id == obs.feedback_id else obs.rx_torque
            before = rx.rejected[Status.NOT_SYNCED]
            kind = obs.accept(can.Message(arbitration_id=frame_id, data=data,
                                          is_extended_id=False))
            if kind is None:
                self.unsynced += rx.rejected[Status.NOT_SYNCED] - before
                return None
            return rx.codec.name, dict(zip(rx.codec.signal_names, rx.values, strict=True))
        obs.accept(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
        return decode(self.codec, frame_id, data)


def is_state(state: State) -> Callable[[str, dict[str, float]], bool]:
    return lambda name, v: name == "CONTROLLER_STATUS" and v["CtrlStatus_State"] == state


def is_operator(command: int) -> Callable[[str, dict[str, float]], bool]:
    return lambda name, v: name == "OPERATOR_COMMAND" and v["OpCmd_Command"] == command


def torque(name: str, v: dict[str, float]) -> bool:
    return name == "TORQUE_COMMAND"


def drives_on(name: str, v: dict[str, float]) -> bool:
    return name == "TORQUE_COMMAND" and v["TorqueCmd_Enable"] == 1


def drives_off(name: str, v: dict[str, float]) -> bool:
    return name == "TORQUE_COMMAND" and v["TorqueCmd_Enable"] == 0 \
        and v["TorqueCmd_Joint1"] == 0 and v["TorqueCmd_Joint2"] == 0


class Processes:
    """Background processes of one scenario, each logging to a file; all stopped at the end."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, argv: list[str], **kwargs: Any) -> subprocess.Popen[bytes]:
        with open(self.folder / f"{name}.out", "wb") as log:
            proc = subprocess.Popen(argv, stdout=kwargs.pop("stdout", log),
                                    stderr=subprocess.STDOUT, **kwargs)
        self.procs[name] = proc
        return proc

    def output(self, name: str) -> str:
        return (self.folder / f"{name}.out").read_text(errors="replace")

    def check_alive(self) -> None:
        for name, proc in self.procs.items():
            if proc.poll() is not None:
                raise AssertionError(f"{name} exited early ({proc.returncode}):\n"
                                     + self.output(name)[-3000:])

    def interrupt(self, name: str) -> int:
        """Ctrl-C, as a user stops a node; its exit status."""
        proc = self.procs.pop(name)
        proc.send_signal(signal.SIGINT)
        return proc.wait(timeout=WAIT_S)

    def __enter__(self) -> Processes:
        return self

    def __exit__(self, *exc: object) -> None:
        """Ctrl-C first (a node then writes its summary, which a failure needs), then kill."""
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


class BusWatch:
    """The test's own socket on the bus: every frame the project codec accepts, decoded
    (others only counted in ``undecodable``), and every frame as it came (``raw``: kernel
    timestamp, ID, data).  ``dropped()`` says whether the kernel kept any from us."""

    def __init__(self, channel: str, processes: Processes | None = None) -> None:
        self.codec = load_codec()
        self.decoder = FrameDecoder(self.codec)
        self.channel = channel
        self.bus = can.Bus(interface="socketcan", channel=channel)
        big_receive_buffer(self.bus)
        self.frames: list[tuple[str, dict[str, float]]] = []
        self.raw: list[Frame] = []
        self.undecodable = 0
        self.changed = threading.Condition()
        self.processes = processes
        self.notifier = can.Notifier(self.bus, [self._on_message])
        self._marker_bus: can.BusABC | None = None  # ours does not hear its own frames

    def _on_message(self, msg: can.Message) -> None:
        before = self.decoder.unsynced
        decoded = self.decoder(msg.arbitration_id, bytes(msg.data))
        with self.changed:
            self.raw.append(Frame(f"{msg.timestamp:.6f}", msg.channel or "",
                                  msg.arbitration_id, bytes(msg.data)))
            if decoded is not None:
                self.frames.append(decoded)
            elif self.decoder.unsynced == before and msg.arbitration_id != MARKER_ID:
                self.undecodable += 1  # not before a sync, not the tests' own marker
            self.changed.notify_all()

    def count(self) -> int:
        with self.changed:
            return len(self.frames)

    def wait_for(self, match: Callable[[str, dict[str, float]], bool], what: str,
                 start: int = 0) -> int:
        """Index of the first frame from ``start`` on that matches."""
        deadline = time.monotonic() + WAIT_S
        i = start
        with self.changed:
            while True:
                while i < len(self.frames):
                    if match(*self.frames[i]):
                        return i
                    i += 1
                if self.processes is not None:
                    self.processes.check_alive()
                if time.monotonic() > deadline:
                    raise AssertionError(f"no {what} on the bus within {WAIT_S:g} s; "
                                         f"seen: {self.summary()}")
                self.changed.wait(1.0)  # woken by each frame; the timeout checks processes

    def summary(self) -> str:
        """Frames per message and the controller states reported, for failure messages."""
        names: dict[str, int] = {}
        states: dict[str, int] = {}
        for name, v in self.frames:
            names[name] = names.get(name, 0) + 1
            if name == "CONTROLLER_STATUS":
                state = State(int(v["CtrlStatus_State"])).name
                if state == "FAULT":
                    state += f"({FaultReason(int(v['CtrlStatus_FaultReason'])).name})"
                states[state] = states.get(state, 0) + 1
        outputs = {n: self.processes.output(n)[-800:] for n in self.processes.procs} \
            if self.processes else {}
        return f"{names} states {states} undecodable {self.undecodable} outputs {outputs}"

    def mark(self, byte: int) -> None:
        """Send a marker frame and wait until we have read it: every frame sent before it
        is in ``frames``/``raw`` then (our reading thread lags behind the bus under an
        emulator; a snapshot right after a node exits can miss its last frames)."""
        if self._marker_bus is None:
            self._marker_bus = can.Bus(interface="socketcan", channel=self.channel)
        send_marker(self._marker_bus, byte)
        deadline = time.monotonic() + WAIT_S
        with self.changed:
            while not any(f.frame_id == MARKER_ID and f.data[:1] == bytes((byte,))
                          for f in reversed(self.raw)):
                if time.monotonic() > deadline:
                    raise AssertionError(f"our own marker {byte:02X} never came back")
                self.changed.wait(1.0)

    def dropped(self) -> int | None:
        """Frames the kernel dropped on our socket (its buffer full): then ``frames`` is
        not the whole bus."""
        return socket_drops(self.bus.socket)  # type: ignore[attr-defined]

    def close(self) -> None:
        self.notifier.stop()
        self.bus.shutdown()
        if self._marker_bus is not None:
            self._marker_bus.shutdown()

    def __enter__(self) -> BusWatch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def big_receive_buffer(bus: can.BusABC) -> None:
    """8 MB of socket buffer (as candump -r 8388608): the nodes in lockstep run flat out
    and the test's decoding thread must not lose frames while the emulator stalls it."""
    sock = bus.socket  # type: ignore[attr-defined]
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, RECEIVE_BUFFER)
    except OSError:  # not root: as much as net.core.rmem_max allows
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)


def wait_for_text(path: Path, found: Callable[[str], bool], what: str,
                  processes: Processes | None = None) -> str:
    """Poll a file that a process writes until its text satisfies ``found``."""
    deadline = time.monotonic() + WAIT_S
    while True:
        text = path.read_text(errors="replace") if path.exists() else ""
        if found(text):
            return text
        if processes is not None:
            processes.check_alive()
        if time.monotonic() > deadline:
            raise AssertionError(f"no {what} in {path} within {WAIT_S:g} s:\n{text[-2000:]}")
        time.sleep(0.2)  # re-read interval of the file being written


def send_marker(bus: can.BusABC, byte: int) -> None:
    bus.send(can.Message(arbitration_id=MARKER_ID, is_extended_id=False, data=[byte]))


class Candump:
    """``candump ARGS vcan0`` writing to a file, known to be listening before we go on and
    to have written everything sent before it is stopped (marker frames on both ends)."""

    def __init__(self, channel: str, path: Path, *args: str) -> None:
        self.channel, self.path, self.args = channel, path, args

    def __enter__(self) -> Candump:
        self.out = open(self.path, "w")  # noqa: SIM115 - closed in __exit__
        self.proc = subprocess.Popen(["candump", *self.args, "-r", str(RECEIVE_BUFFER),
                                      self.channel],
                                     stdout=self.out, stderr=subprocess.STDOUT)
        self.bus = can.Bus(interface="socketcan", channel=self.channel)
        self._mark(0xAA)
        return self

    def _mark(self, byte: int) -> None:
        """Send marker frames until candump has printed one (it listens from some moment on)."""
        deadline = time.monotonic() + WAIT_S
        wanted = re.compile(rf"\b7FF\b.*\b{byte:02X}\b")
        while not any(wanted.search(line) for line in self.path.read_text().splitlines()):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"candump is not capturing: {self.path.read_text()}")
            send_marker(self.bus, byte)
            time.sleep(0.2)  # candump prints within this on an idle guest; else resend

    def __exit__(self, *exc: object) -> None:
        try:
            if exc[0] is None:
                self._mark(0xEE)  # everything sent before this is in the file now
        finally:
            self.bus.shutdown()
            self.proc.send_signal(signal.SIGINT)
            self.proc.wait(timeout=WAIT_S)
            self.out.close()
