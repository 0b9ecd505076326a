"""Fault injection on the plant side: the bus between drive and controller, and the sea.

Bus faults act on the frames the plant sends (encoder feedback) and receives (torque
commands); every injected fault is counted so a test can check that the controller counted
the same number.  The random stream is seeded: a lockstep run with faults is repeatable.

The current is uniform in the arm's plane: a constant part plus a first-order Gauss-Markov
part per axis, u' = -u / tau + sigma sqrt(2 / tau) w (stationary standard deviation sigma).
Its effect is drag on the relative velocity; the Froude-Krylov force of an accelerating
current is neglected (the Gauss-Markov part is slow).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from uwarm_common.config import require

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

    def __post_init__(self) -> None:
        for name in ("drop_rate", "duplicate_rate", "corrupt_rate", "reorder_rate"):
            v = getattr(self, name)
            require(0.0 <= v <= 1.0, f"{name} = {v}: expected a probability 0..1")
        require(self.delay_ms >= 0 and self.jitter_ms >= 0, "delay_ms, jitter_ms must be >= 0")


@dataclass(frozen=True)
class CurrentConfig:
    speed: float = 0.0  # constant part [m/s]
    direction_deg: float = 0.0  # from +x, in the arm's plane
    gm_sigma: float = 0.0  # Gauss-Markov standard deviation per axis [m/s]
    gm_tau: float = 5.0  # its correlation time [s]
    seed: int = 3

    def __post_init__(self) -> None:
        require(self.speed >= 0 and self.gm_sigma >= 0, "current speed, gm_sigma must be >= 0")
        require(self.gm_tau > 0, "gm_tau must be > 0")

    @property
    def active(self) -> bool:
        return self.speed > 0 or self.gm_sigma > 0


@dataclass(frozen=True)
class FaultConfig:
    bus: BusFaults = field(default_factory=BusFaults)
    current: CurrentConfig = field(default_factory=CurrentConfig)

    def active_bits(self, encoder_noise: float, saturation: bool) -> int:
        b = self.bus
        flags = {"drop": b.drop_rate > 0, "delay": b.delay_ms > 0 or b.jitter_ms > 0,
                 "duplicate": b.duplicate_rate > 0, "corrupt": b.corrupt_rate > 0,
                 "current": self.current.active, "noise": encoder_noise > 0,
                 "reorder": b.reorder_rate > 0, "saturation": saturation}
        return sum(1 << FAULT_BITS[k] for k, on in flags.items() if on)

    def active_names(self, encoder_noise: float, saturation: bool) -> list[str]:
        bits = self.active_bits(encoder_noise, saturation)
        return [k for k, i in FAULT_BITS.items() if bits >> i & 1]


class Current:
    """The water current's (x, y) velocity, stepped once per period."""

    def __init__(self, cfg: CurrentConfig) -> None:
        self.cfg = cfg
        a = math.radians(cfg.direction_deg)
        self.base = (cfg.speed * math.cos(a), cfg.speed * math.sin(a))
        self.gm = [0.0, 0.0]
        self._rng = random.Random(cfg.seed)

    def step(self, dt: float) -> tuple[float, float]:
        c = self.cfg
        if c.gm_sigma > 0:
            k = dt / c.gm_tau
            g = c.gm_sigma * math.sqrt(2.0 * k)
            for i in (0, 1):
                self.gm[i] += -self.gm[i] * k + g * self._rng.gauss(0.0, 1.0)
        return self.base[0] + self.gm[0], self.base[1] + self.gm[1]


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
