"""The bound receiver's 1 kHz fast path decides every frame as the full path does.

Two receivers of one stream, one with ``fast_path`` off (every frame by the full path, the
reference), get the same frames at the same times: in order, lost, late, repeated, replayed
from earlier, damaged, cut short, after silences longer than the sync gap, with syncs and
epoch changes between.  Each verdict and the whole state after it must be equal.
"""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from uwarm_common.codec import Receiver, load_codec
from uwarm_common.protocol import bound_receiver, bound_transmitter, epoch_bits

CODEC = load_codec()
MS = 1_000_000
STATE = ("freshness", "last_counter", "accepted", "lost", "rejected", "values", "epoch_latched",
         "epoch_changes", "_sync_epoch", "_failures", "_run_fv", "_run_ns", "_last_accept_ns",
         "needs_sync")

EVENT = st.one_of(
    st.tuples(st.just("next"), st.integers(1, 5)),  # the next frame, 0-4 lost before it
    st.tuples(st.just("replay"), st.integers(1, 40)),  # a frame sent k frames ago
    st.tuples(st.just("damage"), st.integers(0, 7)),  # the next frame with one byte flipped
    st.tuples(st.just("short"), st.integers(0, 7)),  # the next frame cut to this length
    st.tuples(st.just("silence"), st.integers(1, 40)),  # ms without a frame
    st.tuples(st.just("sync"), st.integers(-2, 2)),  # the sender's epoch (+- a little) published
    st.tuples(st.just("restart"), st.integers(0, 1 << 20)),  # a new sender, another epoch
)


def state(rx: Receiver) -> dict[str, object]:
    return {k: (list(v) if isinstance(v := getattr(rx, k), list) else v) for k in STATE}


@settings(max_examples=300, deadline=None)
@given(start=st.integers(0, 1 << 20), latch=st.booleans(),
       events=st.lists(EVENT, min_size=1, max_size=120))
def test_fast_and_full_paths_agree_on_every_frame(start: int, latch: bool,
                                                   events: list[tuple[str, int]]) -> None:
    tx = bound_transmitter(CODEC, "ENCODER_FEEDBACK", start)
    fast, full = (bound_receiver(CODEC, "ENCODER_FEEDBACK", latch_epoch_change=latch)
                  for _ in range(2))
    full._fast = False
    j1 = CODEC["ENCODER_FEEDBACK"].index("Encoder_Joint1")
    sent: list[bytes] = []
    now = 10 * MS

    def frame() -> bytes:
        tx.values[j1] = len(sent) % 1000
        sent.append(bytes(tx.pack()))
        return sent[-1]

    for rx in (fast, full):
        rx.synchronise(tx.epoch, now)
    for kind, k in events:
        now += MS
        data: bytes | None = None
        if kind == "next":
            for _ in range(k - 1):
                frame()
            data = frame()
        elif kind == "replay" and len(sent) >= k:
            data = sent[-k]
        elif kind == "damage":
            b = bytearray(frame())
            b[k] ^= 0x10
            data = bytes(b)
        elif kind == "short":
            data = frame()[:k]
        elif kind == "silence":
            now += k * MS
        elif kind == "sync":
            for rx in (fast, full):
                rx.synchronise(tx.epoch + k, now)
        elif kind == "restart":
            tx = bound_transmitter(CODEC, "ENCODER_FEEDBACK", k)
        if data is not None:
            assert fast.accept(data, now) == full.accept(data, now)
        assert state(fast) == state(full)


def test_a_receiver_that_checks_a_mac_never_takes_the_fast_path() -> None:
    """Secured classic judges the MAC in its own ``_decode_at``: the plain decode must not
    decide its frames (it would accept a forged MAC)."""
    from uwarm_common.secured import ClassicSecuredReceiver, authenticator_of

    secured = load_codec("dbc/uwarm_classic_secoc.dbc")
    rx = ClassicSecuredReceiver(secured["ENCODER_FEEDBACK"], bytes(16),
                                epoch_bits(secured, "ENCODER_FEEDBACK"), 3,
                                authenticator=authenticator_of(secured, "ENCODER_FEEDBACK"))
    plain = bound_receiver(CODEC, "ENCODER_FEEDBACK")
    assert not rx._fast and plain._fast


def test_an_in_order_stream_takes_the_fast_path_after_its_first_frame() -> None:
    """Not a vacuous comparison: the full path judges only the first frame after the sync,
    and again a frame after a silence longer than the sync gap."""
    tx = bound_transmitter(CODEC, "ENCODER_FEEDBACK", 12345)
    rx = bound_receiver(CODEC, "ENCODER_FEEDBACK")
    full_calls = []
    real_full = rx._accept_bound_full
    rx._accept_bound_full = lambda data, now: full_calls.append(now) or real_full(data, now)
    rx.synchronise(tx.epoch, MS)
    for k in range(100):
        assert rx.accept(bytes(tx.pack()), (k + 2) * MS) == 0
    assert full_calls == [2 * MS] and rx.accepted == 100
    assert rx.accept(bytes(tx.pack()), 200 * MS) == 0  # 98 ms silent: past the sync gap
    assert full_calls == [2 * MS, 200 * MS]
