"""The plant's injected send faults in time: delayed frames, a frame held behind the next."""

from __future__ import annotations

from plant_emulator.hardware.faults import SendSchedule


class _Wire:
    def __init__(self) -> None:
        self.now = 0
        self.sent: list[tuple[int, str]] = []

    def send(self, frame: str) -> None:
        self.sent.append((self.now, frame))

    def clock(self) -> int:
        return self.now


def test_a_delayed_frame_goes_out_when_its_time_has_come_with_its_copies() -> None:
    wire = _Wire()
    s = SendSchedule(wire.send, wire.clock, lockstep=False)
    s.send("a", 2, 0.0015, False)  # due at 1.5 ms
    s.send("b", 1, 0.0, False)
    assert wire.sent == [(0, "b")]
    wire.now = 1_000_000
    s.release(wire.now)
    assert wire.sent == [(0, "b")]
    wire.now = 1_500_000
    s.release(wire.now)
    assert wire.sent == [(0, "b"), (1_500_000, "a"), (1_500_000, "a")]
    s.release(2_000_000)
    assert len(wire.sent) == 3


def test_a_held_frame_follows_the_next_one_and_only_one_is_held_at_a_time() -> None:
    wire = _Wire()
    s = SendSchedule(wire.send, wire.clock, lockstep=False)
    s.send("a", 1, 0.0, True)
    assert wire.sent == []
    s.send("b", 1, 0.0, True)  # one is held already: this one goes, then the held one
    s.send("c", 2, 0.0, False)
    assert [f for _, f in wire.sent] == ["b", "a", "c", "c"]


def test_lockstep_sends_at_once_whatever_the_delay_or_hold() -> None:
    wire = _Wire()
    s = SendSchedule(wire.send, wire.clock, lockstep=True)
    s.send("a", 1, 0.002, True)
    s.send("b", 0, 0.0, False)  # no copies: nothing
    assert wire.sent == [(0, "a")] and s.pending == [] and s.held is None
