"""An XCP slave in process, with a fake ACTIVE flag and a deterministic seed."""

from __future__ import annotations

import itertools

from controller.config import ControllerConfig
from controller.xcp.slave import XcpSlave, unlock_key
from tests.xcp.master import Master

KEY = bytes(range(16))


class Rig:
    def __init__(self, cfg: ControllerConfig | None = None, key: bytes | None = KEY) -> None:
        self.active = False
        self.refreshed = 0
        counter = itertools.count(1)
        self.slave = XcpSlave(cfg or ControllerConfig(), key=key, a2l=b"A2L TEXT " * 40,
                              a2l_name="uwarm", active=lambda: self.active,
                              refresh=self._refresh,
                              seed=lambda n: next(counter).to_bytes(n, "little"),
                              budget_bits_per_s=500_000.0)
        self.now_us = 0
        self.master = Master(lambda p: self.slave.handle(p, self.now_us))

    def _refresh(self) -> None:
        self.refreshed += 1

    def key_of(self, resource: int, seed: bytes) -> bytes:
        return unlock_key(KEY, resource, seed)

    def unlocked(self) -> Master:
        self.master.connect()
        self.master.unlock(0x01, self.key_of)
        return self.master
