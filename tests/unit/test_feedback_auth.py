"""Secured classic ENCODER_FEEDBACK: authenticated by ENCODER_AUTH, the frame sent after it."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.classic_secoc import CLASSIC_SECOC_DBC, CODEC, KEY, START_MS
from uwarm_common.codec import DbcError, Status, load_codec
from uwarm_common.protocol import epoch_bits
from uwarm_common.secoc import cmac
from uwarm_common.secured import (
    ClassicSecuredReceiver,
    ClassicSecuredTransmitter,
    check_profile_choice,
    cyclic_receiver,
    cyclic_transmitter,
)

FB, AUTH = CODEC["ENCODER_FEEDBACK"], CODEC["ENCODER_AUTH"]
EPOCH_BITS = epoch_bits(CODEC, "ENCODER_FEEDBACK")
PERIOD = 1_000_000


def _tx(key: bytes = KEY, start: int = START_MS) -> ClassicSecuredTransmitter:
    return ClassicSecuredTransmitter(FB, key, EPOCH_BITS, freshness=start, authenticator=AUTH)


def _rx(tx: ClassicSecuredTransmitter, sync_gap_ns: int | None = None
        ) -> ClassicSecuredReceiver:
    """A (real-time, unless ``sync_gap_ns=0``: lockstep) receiver synchronised on the epoch
    the sender published before its first frame."""
    rx = ClassicSecuredReceiver(FB, KEY, EPOCH_BITS, 3, clock_ms=lambda: START_MS,
                                sync_gap_ns=sync_gap_ns, authenticator=AUTH)
    rx.synchronise((START_MS >> FB.counter_width) & ((1 << EPOCH_BITS) - 1))
    return rx


def _pairs(tx: ClassicSecuredTransmitter, n: int, counts: int = 123_456
           ) -> list[tuple[bytes, bytes]]:
    out = []
    for i in range(n):
        tx.values[FB.index("Encoder_Joint1")] = counts + i
        out.append((bytes(tx.pack()), bytes(tx.auth_buffer)))
    return out


def _feed(rx: ClassicSecuredReceiver, pairs: list[tuple[bytes, bytes]], t0: int = PERIOD
          ) -> list[Status]:
    out = []
    for i, (fb, auth) in enumerate(pairs):
        t = t0 + i * PERIOD
        assert rx.hold(fb, t)
        out.append(rx.authenticate(auth, t + 20_000))
    return out


def test_the_dbc_is_the_profile_and_the_constructors_pick_the_authenticator() -> None:
    check_profile_choice(CODEC, False, True)
    assert (AUTH.frame_id, AUTH.length, AUTH.is_fd) == (0x102, 6, False)
    for name in ("uwarm.dbc", "uwarm_fd_secoc.dbc", "uwarm_cia402_pdo.dbc"):
        assert f"BO_ {AUTH.frame_id} " not in Path("dbc", name).read_text()
    tx, rx = cyclic_transmitter(CODEC, FB.name, KEY), cyclic_receiver(CODEC, FB.name, 3, KEY)
    assert isinstance(tx, ClassicSecuredTransmitter) and tx.authenticator is AUTH
    assert isinstance(rx, ClassicSecuredReceiver) and rx.authenticator is AUTH


def test_pairs_verify_and_the_mac_is_the_one_the_dbc_describes() -> None:
    tx = _tx()
    full = tx.full
    pairs = _pairs(tx, 40)
    rx = _rx(tx)
    assert _feed(rx, pairs) == [Status.OK] * 40
    assert (rx.accepted, rx.auth_accepted, sum(rx.rejected), sum(rx.auth_rejected)) == \
        (40, 40, 0, 0)
    assert rx.values[FB.index("Encoder_Joint1")] == 123_456 + 39
    fb, auth = pairs[0]
    # written from the DBC comment: CMAC(key, feedback data ID | FV >> 4 (8 bytes LE) |
    # feedback bytes 1..7 | auth byte 1), first 4 bytes = auth bytes 2..5
    expect = cmac(KEY, FB.data_id.to_bytes(2, "little") + (full >> 4).to_bytes(8, "little")
                  + fb[1:] + auth[1:2])[:4]
    assert auth[2:6] == expect
    assert AUTH.wire_counter(auth) == FB.wire_counter(fb) == full & 0xF


def test_a_frame_whose_authenticator_never_comes_is_refused_unauthenticated() -> None:
    tx = _tx()
    pairs = _pairs(tx, 3)
    rx = _rx(tx)
    assert _feed(rx, pairs[:1]) == [Status.OK]
    assert rx.hold(pairs[1][0], 2 * PERIOD)  # its authenticator is lost
    assert rx.held == 1
    assert rx.expire(2 * PERIOD + PERIOD) == 0  # within 1.5 periods: still waits
    assert rx.hold(pairs[2][0], 3 * PERIOD + 600_000)  # > 1.5 periods later: the old one goes
    assert rx.rejected[Status.UNAUTHENTICATED] == 1 and rx.held == 1
    assert rx.authenticate(pairs[2][1], 3 * PERIOD + 620_000) == Status.OK
    assert rx.accepted == 2  # the unauthenticated sample was never used
    assert rx.values[FB.index("Encoder_Joint1")] == 123_456 + 2
    assert rx.hold(pairs[2][0], 5 * PERIOD)  # a copy, its authenticator already spent
    assert rx.expire(None) == 1  # the end of a run: what still waits is refused
    assert rx.rejected[Status.UNAUTHENTICATED] == 2 and rx.held == 0


def test_a_late_authenticator_is_refused_and_so_is_its_frame() -> None:
    tx = _tx()
    (fb, auth), = _pairs(tx, 1)
    rx = _rx(tx)
    assert rx.hold(fb, PERIOD)
    assert rx.authenticate(auth, PERIOD + 2 * PERIOD) == Status.UNAUTHENTICATED
    assert (rx.accepted, rx.rejected[Status.UNAUTHENTICATED],
            rx.auth_rejected[Status.UNAUTHENTICATED]) == (0, 1, 1)


def test_a_forged_mac_is_refused_and_the_real_frame_still_verifies() -> None:
    tx = _tx()
    (fb, auth), = _pairs(tx, 1)
    forger = _tx(key=bytes(16))  # the same layout and freshness, without the key
    _, forged_auth = _pairs(forger, 1)[0]
    rx = _rx(tx)
    assert rx.hold(fb, PERIOD)
    assert rx.authenticate(forged_auth, PERIOD + 1000) == Status.BAD_MAC
    flipped = bytearray(auth)
    flipped[5] ^= 0x01
    assert rx.authenticate(bytes(flipped), PERIOD + 2000) in (Status.BAD_MAC, Status.BAD_CRC)
    assert rx.accepted == 0
    assert rx.authenticate(auth, PERIOD + 3000) == Status.OK  # its own, after the forgeries
    assert rx.auth_rejected[Status.BAD_MAC] >= 1 and sum(rx.rejected) == 0


def test_a_forged_feedback_frame_with_a_valid_crc_is_never_used() -> None:
    """The spoofer knows the epoch (published) and writes a valid bound CRC, but no MAC."""
    tx = _tx()
    forger = _tx(key=bytes(16))
    real = _pairs(tx, 1)[0]
    forged = _pairs(forger, 1, counts=-5_000_000)[0]
    rx = _rx(tx)
    assert rx.hold(real[0], PERIOD)
    assert rx.hold(forged[0], PERIOD + 100)  # the forged frame, same counter
    assert rx.authenticate(forged[1], PERIOD + 200) == Status.BAD_MAC
    assert rx.authenticate(real[1], PERIOD + 300) == Status.OK
    assert rx.values[FB.index("Encoder_Joint1")] == 123_456
    rx.expire(None)
    assert rx.accepted == 1 and rx.rejected[Status.UNAUTHENTICATED] == 1


def test_a_replayed_old_authenticator_is_refused() -> None:
    tx = _tx()
    pairs = _pairs(tx, 20)
    rx = _rx(tx)
    assert _feed(rx, pairs[:18]) == [Status.OK] * 18
    # the whole old pair again: two frames old (REPLAYED), and 14 frames old (its 4-bit
    # counter reads as 2 ahead: that freshness fails the epoch-bound CRC or the MAC)
    assert rx.hold(pairs[15][0], 19 * PERIOD)
    assert rx.authenticate(pairs[15][1], 19 * PERIOD + 50) == Status.REPLAYED
    assert rx.hold(pairs[3][0], 19 * PERIOD + 60)
    assert rx.authenticate(pairs[3][1], 19 * PERIOD + 100) in (Status.BAD_CRC, Status.BAD_MAC)
    rx.expire(None)
    # the newest pair again: the same freshness
    assert rx.hold(pairs[17][0], 19 * PERIOD + 200)
    assert rx.authenticate(pairs[17][1], 19 * PERIOD + 300) == Status.STALE
    # an old authenticator (16 frames ago: the same 4-bit counter) for the next real frame
    assert pairs[2][1][1] & 0xF == pairs[18][1][1] & 0xF
    assert rx.hold(pairs[18][0], 20 * PERIOD)
    assert rx.authenticate(pairs[2][1], 20 * PERIOD + 100) == Status.BAD_MAC
    assert rx.authenticate(pairs[18][1], 20 * PERIOD + 200) == Status.OK
    assert rx.accepted == 19
    assert rx.values[FB.index("Encoder_Joint1")] == 123_456 + 18


def test_a_frame_paired_with_another_frames_authenticator_is_refused() -> None:
    tx = _tx()
    pairs = _pairs(tx, 3)
    rx = _rx(tx)
    assert _feed(rx, pairs[:1]) == [Status.OK]
    # the next frame with the authenticator of the one after it: the counters differ
    assert rx.hold(pairs[1][0], 2 * PERIOD)
    assert rx.authenticate(pairs[2][1], 2 * PERIOD + 100) == Status.UNAUTHENTICATED
    # a frame whose payload differs from what its authenticator covers (same counter)
    other = ClassicSecuredTransmitter(FB, KEY, EPOCH_BITS, freshness=START_MS,
                                      authenticator=AUTH)
    spliced = _pairs(other, 2, counts=7)[1][0]  # the same freshness as pairs[1], other counts
    assert spliced != pairs[1][0] and FB.wire_counter(spliced) == FB.wire_counter(pairs[1][0])
    rx2 = _rx(tx)
    _feed(rx2, pairs[:1])
    assert rx2.hold(spliced, 2 * PERIOD)
    assert rx2.authenticate(pairs[1][1], 2 * PERIOD + 100) == Status.BAD_MAC
    assert (rx.accepted, rx2.accepted) == (1, 1)


def test_lockstep_has_no_time_limit_but_an_overtaken_frame_is_refused() -> None:
    """Lockstep: a loaded host may pause the plant between the two frames for any time."""
    tx = _tx()
    pairs = _pairs(tx, 3)
    rx = _rx(tx, sync_gap_ns=0)
    assert rx.hold(pairs[0][0], PERIOD)
    assert rx.expire(PERIOD + 50 * PERIOD) == 0
    assert rx.authenticate(pairs[0][1], PERIOD + 60 * PERIOD) == Status.OK
    assert rx.hold(pairs[1][0], 70 * PERIOD)  # its authenticator is lost
    assert rx.hold(pairs[2][0], 71 * PERIOD)
    assert rx.authenticate(pairs[2][1], 71 * PERIOD + 100) == Status.OK
    assert rx.rejected[Status.UNAUTHENTICATED] == 1 and rx.held == 0  # overtaken
    assert (rx.accepted, rx.lost) == (2, 1)


def test_lost_pairs_are_counted_and_tracking_goes_on() -> None:
    tx = _tx()
    pairs = _pairs(tx, 10)
    rx = _rx(tx)
    kept = pairs[:4] + pairs[6:]  # two periods lost on the bus
    assert _feed(rx, kept) == [Status.OK] * 8
    assert rx.lost == 2


def test_the_profile_check_refuses_a_bad_authenticator_layout(tmp_path: Path) -> None:
    text = Path(CLASSIC_SECOC_DBC).read_text()
    cases = {
        "EncoderAuth_MAC : 16|32": "EncoderAuth_MAC : 32|16",  # MAC too short
        "EncoderAuth_Counter : 8|4@1+ (1,0) [0|15]": "EncoderAuth_Counter : 8|3@1+ (1,0) [0|7]",
        'BA_ "GenMsgCycleTime" BO_ 258 1;': 'BA_ "GenMsgCycleTime" BO_ 258 10;',
        "BO_ 258 ENCODER_AUTH": "BO_ 250 ENCODER_AUTH",
    }
    for old, new in cases.items():
        assert old in text
        path = tmp_path / "bad.dbc"
        body = text.replace(old, new)
        if old.startswith("BO_"):
            body = body.replace("BO_ 258 ", "BO_ 250 ").replace(" 258 ", " 250 ")
        path.write_text(body)
        with pytest.raises(DbcError, match="ENCODER_AUTH"):
            check_profile_choice(load_codec(path), False, True)
    path = tmp_path / "none.dbc"
    start = text.index("BO_ 258 ENCODER_AUTH")
    body = text[:start] + text[text.index("BO_ 512 ", start):]
    body = "\n".join(line for line in body.splitlines() if " 258 " not in line)
    path.write_text(body)
    with pytest.raises(DbcError, match="ENCODER_FEEDBACK is not authenticated"):
        check_profile_choice(load_codec(path), False, True)
