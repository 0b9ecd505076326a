"""Fault injection on the plant side: the frames between drive and controller.

Bus faults act on the frames the plant sends (encoder feedback) and receives (torque
commands); every injected fault is counted so a test can check that the controller counted
the same number.  The random stream is seeded: a lockstep run with faults is repeatable.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar, Generic, TypeVar

from uwarm_common.config import Bounds, Range, check_bounds, require

Frame = TypeVar("Frame")  # the hardware's frame type (can.Message): no bus in this module

FAULT_BITS = {"drop": 0, "delay": 1, "duplicate": 2, "corrupt": 3, "current": 4, "noise": 5,
              "reorder": 6, "saturation": 7}


@dataclass(frozen=True)
class BusFaults:
    drop_rate: float = 0.0  # probability a frame (either direction) is lost
    duplicate_rate: float = 0.0  # probability a sent frame is sent twice
    corrupt_rate: float = 0.0  # probability one random bit of a sent frame flips
    reorder_rate: float = 0.0  # probability a sent frame is held back behind the next
    delay_ms: float = 0.0  # extra latency of sent frames (real-time mode)
    jitter_ms: float = 0.0  # uniform 0..jitter added to the delay (real-time mode)
    seed: int = 7

    BOUNDS: ClassVar[Bounds] = {
        **{n: Range(0.0, 1.0) for n in ("drop_rate", "duplicate_rate", "corrupt_rate",
                                        "reorder_rate")},
        "delay_ms": Range(0.0, 10000.0, unit="ms"),
        "jitter_ms": Range(0.0, 10000.0, unit="ms"),
        "seed": Range(0, 2**63 - 1),
    }

    def __post_init__(self) -> None:
        for name in ("drop_rate", "duplicate_rate", "corrupt_rate", "reorder_rate"):
            v = getattr(self, name)
            require(0.0 <= v <= 1.0, f"{name} = {v}: expected a probability 0..1")
        require(self.delay_ms >= 0 and self.jitter_ms >= 0, "delay_ms, jitter_ms must be >= 0")
        check_bounds(self, self.BOUNDS)


@dataclass(frozen=True)
class FaultConfig:
    """Faults perturb frames and measurements only; the sea (the current) is physics and
    lives in the plant's own config."""

    bus: BusFaults = field(default_factory=BusFaults)

    def active_bits(self, encoder_noise: float, saturation: bool, current: bool) -> int:
        b = self.bus
        flags = {"drop": b.drop_rate > 0, "delay": b.delay_ms > 0 or b.jitter_ms > 0,
                 "duplicate": b.duplicate_rate > 0, "corrupt": b.corrupt_rate > 0,
                 "current": current, "noise": encoder_noise > 0,
                 "reorder": b.reorder_rate > 0, "saturation": saturation}
        return sum(1 << FAULT_BITS[k] for k, on in flags.items() if on)

    def active_names(self, encoder_noise: float, saturation: bool, current: bool) -> list[str]:
        bits = self.active_bits(encoder_noise, saturation, current)
        return [k for k, i in FAULT_BITS.items() if bits >> i & 1]


class BusFaultInjector:
    """Decides the fate of each frame; counts everything it does."""

    def __init__(self, cfg: BusFaults) -> None:
        self.cfg = cfg
        self._rng = random.Random(cfg.seed)
        self.counts = {"tx_dropped": 0, "rx_dropped": 0, "duplicated": 0, "corrupted": 0,
                       "reordered": 0, "delayed": 0}

    @property
    def active(self) -> bool:
        c = self.cfg
        return any((c.drop_rate, c.duplicate_rate, c.corrupt_rate, c.reorder_rate, c.delay_ms,
                    c.jitter_ms))

    def drop_rx(self) -> bool:
        if self.cfg.drop_rate and self._rng.random() < self.cfg.drop_rate:
            self.counts["rx_dropped"] += 1
            return True
        return False

    def plan_tx(self, data: bytearray) -> tuple[int, float, bool]:
        """For one outgoing frame: (copies to send 0/1/2, delay [s], hold for reorder).

        May flip one bit of ``data`` in place (corruption)."""
        c, rng = self.cfg, self._rng
        if c.drop_rate and rng.random() < c.drop_rate:
            self.counts["tx_dropped"] += 1
            return 0, 0.0, False
        if c.corrupt_rate and rng.random() < c.corrupt_rate:
            bit = rng.randrange(8 * len(data))
            data[bit // 8] ^= 1 << (bit % 8)
            self.counts["corrupted"] += 1
        copies = 1
        if c.duplicate_rate and rng.random() < c.duplicate_rate:
            copies = 2
            self.counts["duplicated"] += 1
        delay = 0.0
        if c.delay_ms or c.jitter_ms:
            delay = (c.delay_ms + rng.random() * c.jitter_ms) * 1e-3
            self.counts["delayed"] += 1
        hold = bool(c.reorder_rate and rng.random() < c.reorder_rate)
        if hold:
            self.counts["reordered"] += 1
        return copies, delay, hold


class SendSchedule(Generic[Frame]):
    """The injector's plan for one sent frame, carried out in time: a delayed frame waits
    until ``release`` is past its time, a held one goes out behind the next frame
    (reordered); both in real time only (lockstep has no time to delay in)."""

    def __init__(self, send: Callable[[Frame], object], clock: Callable[[], int],
                 lockstep: bool) -> None:
        self._send = send
        self.clock = clock
        self.lockstep = lockstep
        self.pending: list[tuple[int, Frame, int]] = []  # delayed (release, frame, copies)
        self.held: tuple[Frame, int] | None = None  # frame held back for reordering

    def send(self, frame: Frame, copies: int, delay: float, hold: bool) -> None:
        """``copies``, ``delay`` and ``hold`` as ``BusFaultInjector.plan_tx`` gave them."""
        if not self.lockstep:
            if delay > 0.0:
                self.pending.append((self.clock() + int(delay * 1e9), frame, copies))
                return
            if hold and self.held is None:
                self.held = (frame, copies)
                return
        for _ in range(copies):
            self._send(frame)
        if self.held is not None:
            held, n = self.held
            self.held = None
            for _ in range(n):
                self._send(held)

    def release(self, now: int) -> None:
        """Send the delayed frames whose time has come."""
        if self.pending:
            due = [p for p in self.pending if p[0] <= now]
            if due:
                self.pending = [p for p in self.pending if p[0] > now]
                for _, frame, n in due:
                    for _ in range(n):
                        self._send(frame)
