"""Authenticated operator commands: AES-CMAC against RFC 4493, key files, every refusal."""

from __future__ import annotations

import pytest

from uwarm_common.codec import Status, load_codec
from uwarm_common.protocol import OpCommand, OpTarget, Refusal
from uwarm_common.secoc import (
    CommandVerifier,
    KeyFileError,
    NonceSource,
    OperatorInbox,
    cmac,
    load_key,
    make_command,
    truncated_mac,
)

OP = load_codec()["OPERATOR_COMMAND"]
# RFC 4493 section 4, typed in from the RFC
RFC_KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
RFC_M64 = bytes.fromhex("6bc1bee22e409f96e93d7e117393172aae2d8a571e03ac9c9eb76fac45af8e51"
                        "30c81c46a35ce411e5fbc1191a0a52eff69f2445df4f9b17ad2b417be66c3710")
KEY = bytes(range(16))


@pytest.mark.parametrize(("length", "tag"), [
    (0, "bb1d6929e95937287fa37d129b756746"),
    (16, "070a16b46b4d4144f79bdd9dd04a287c"),
    (40, "dfa66747de9ae63030ca32611497c827"),
    (64, "51f0bebf7e3b9d92fc49741779363cfe"),
])
def test_cmac_matches_rfc_4493(length, tag) -> None:
    assert cmac(RFC_KEY, RFC_M64[:length]).hex() == tag


def test_truncated_mac_is_the_first_four_bytes_in_frame_order() -> None:
    nonce = 0xDEADBEEF
    frame = make_command(OP, 3, OpCommand.ENABLE, 0, OpTarget.CONTROLLER, nonce, KEY)
    msg = nonce.to_bytes(4, "little") + OP.data_id.to_bytes(2, "little") + bytes((1, 0, 0))
    assert frame[4:8] == cmac(KEY, msg)[:4]
    assert int.from_bytes(frame[4:8], "little") == truncated_mac(KEY, nonce, OP.data_id, 1, 0, 0)


def test_key_file_must_be_private_and_well_formed(tmp_path) -> None:
    path = tmp_path / "op.key"
    path.write_text(KEY.hex() + "\n")
    path.chmod(0o644)
    with pytest.raises(KeyFileError, match=r"accessible by group/others \(mode 0644\); run: "
                                           r"chmod 600"):
        load_key(path)
    path.chmod(0o600)
    assert load_key(path) == KEY
    path.write_bytes(KEY)
    assert load_key(path) == KEY
    path.write_text("not a key")
    with pytest.raises(KeyFileError, match="expected an AES-128 key"):
        load_key(path)
    with pytest.raises(KeyFileError, match="No such file"):
        load_key(tmp_path / "missing.key")


def _verifier(target=OpTarget.CONTROLLER) -> CommandVerifier:
    return CommandVerifier(OP, KEY, target)


def test_verifier_accepts_the_answer_to_the_current_nonce_only() -> None:
    nonces = NonceSource(0)
    frame = make_command(OP, 1, OpCommand.SELECT_LAW, 2, OpTarget.CONTROLLER, nonces.current,
                         KEY)
    verdict = _verifier().verify(frame, nonces.current, nonces.previous)
    assert verdict.accepted and verdict.command == OpCommand.SELECT_LAW and verdict.law == 2
    nonces.rotate(10)  # the node draws a new nonce after every authenticated command
    again = _verifier().verify(frame, nonces.current, nonces.previous)
    assert not again.accepted and again.refusal == Refusal.STALE_NONCE


def test_every_refusal() -> None:
    nonce = 0x01020304
    v = _verifier()
    good = make_command(OP, 1, OpCommand.ENABLE, 0, OpTarget.CONTROLLER, nonce, KEY)
    # no MAC at all
    bare = make_command(OP, 1, OpCommand.ENABLE)
    assert v.verify(bare, nonce).refusal == Refusal.NOT_AUTHENTICATED
    # a wrong key, a flipped command or law under the same MAC: BAD_MAC
    other = make_command(OP, 1, OpCommand.ENABLE, 0, OpTarget.CONTROLLER, nonce, bytes(16))
    assert v.verify(other, nonce).refusal == Refusal.BAD_MAC
    # ENABLE's MAC moved onto a RESET frame (CRC recomputed, as any sender can)
    values = [0.0] * len(OP.signals)
    for name, value in (("OpCmd_Command", OpCommand.RESET),
                        ("OpCmd_MAC", int.from_bytes(good[4:8], "little"))):
        values[OP.index(name)] = float(value)
    spliced = bytearray(8)
    OP.encode(values, spliced)
    assert v.verify(bytes(spliced), nonce).refusal == Refusal.BAD_MAC
    corrupt = bytearray(good)
    corrupt[2] ^= 1
    assert v.verify(bytes(corrupt), nonce).status == Status.BAD_CRC
    # a recorded answer to an earlier nonce
    assert v.verify(good, 0x99, previous=[nonce]).refusal == Refusal.STALE_NONCE
    assert v.verify(good, 0x99).refusal == Refusal.BAD_MAC  # forgotten nonce: just wrong
    # the plant's RESET answer is not the controller's business
    plant_reset = make_command(OP, 1, OpCommand.RESET, 0, OpTarget.PLANT, nonce, KEY)
    ignored = v.verify(plant_reset, nonce)
    assert not ignored.accepted and not ignored.for_us and ignored.refusal == Refusal.NONE
    assert _verifier(OpTarget.PLANT).verify(plant_reset, nonce).accepted


@pytest.mark.parametrize("command", [OpCommand.ESTOP, OpCommand.DISABLE,
                                     OpCommand.STOP_TRAJECTORY])
def test_stopping_needs_no_key(command) -> None:
    assert _verifier().verify(make_command(OP, 5, command), 0x1234).accepted


def test_without_a_key_every_command_is_accepted_as_today() -> None:
    v = CommandVerifier(OP, None, OpTarget.CONTROLLER)
    assert v.verify(make_command(OP, 1, OpCommand.ENABLE), 0).accepted


def test_nonce_expires_after_its_lifetime_with_a_short_grace() -> None:
    ms = 1_000_000
    nonces = NonceSource(0, lifetime_ns=1000 * ms, grace_ns=50 * ms)
    first = nonces.current
    assert nonces.tick(999 * ms) == first and nonces.valid(999 * ms) == (first,)
    second = nonces.tick(1000 * ms)
    assert second != first and first in nonces.previous
    # an operator that read `first` just before the expiry is still answered...
    frame = make_command(OP, 1, OpCommand.ENABLE, 0, OpTarget.CONTROLLER, first, KEY)
    assert _verifier().verify(frame, nonces.valid(1020 * ms), nonces.previous).accepted
    # ...but not after the grace, and never after a command rotated the nonce
    late = _verifier().verify(frame, nonces.valid(1050 * ms), nonces.previous)
    assert late.refusal == Refusal.STALE_NONCE
    nonces.tick(2000 * ms)
    nonces.rotate(2001 * ms)
    assert nonces.valid(2002 * ms) == (nonces.current,)


@pytest.mark.parametrize("target", [OpTarget.CONTROLLER, OpTarget.PLANT])
def test_a_command_without_a_mac_leaves_the_nonce_an_operator_is_answering(target) -> None:
    """Issue 26: an unauthenticated RESET judged after an operator read the nonce rotated
    it, and the operator's MAC'd RESET was refused STALE_NONCE.  A frame with no MAC is no
    guess at the nonce: refused, and the nonce stays; one with a wrong MAC still rotates."""
    ms = 1_000_000
    inbox = OperatorInbox(OP, KEY, target, 0)
    nonce = inbox.nonces.current  # read off the challenge frame by the operator
    bare = inbox.judge(make_command(OP, 1, OpCommand.RESET, 0, target), 1 * ms)
    assert bare is not None and bare.refusal == Refusal.NOT_AUTHENTICATED
    assert inbox.nonces.current == nonce
    genuine = inbox.judge(make_command(OP, 2, OpCommand.RESET, 0, target, nonce, KEY), 2 * ms)
    assert genuine is not None and genuine.accepted, genuine
    assert inbox.nonces.current != nonce  # judged on its MAC: this nonce never works again
    guess = inbox.nonces.current
    wrong = inbox.judge(make_command(OP, 3, OpCommand.RESET, 0, target, guess, bytes(16)),
                        3 * ms)
    assert wrong is not None and wrong.refusal == Refusal.BAD_MAC
    assert inbox.nonces.current != guess  # one guess per nonce


def test_the_gate_names_the_nonce_each_judged_command_answered() -> None:
    """What the *_VERDICT frames are MAC'd to (``OperatorGate.answered``): the nonce the
    command's MAC answered, so its sender finds its verdict.  Before, the nodes took the nonce
    current when it came: an answer to a nonce just expired (accepted in the grace) or to an
    old one (STALE_NONCE) got a verdict about another nonce, and the tool waited in vain."""
    ms = 1_000_000
    inbox = OperatorInbox(OP, KEY, OpTarget.PLANT, 0)
    expired = inbox.nonces.current
    inbox.nonces.tick(1000 * ms)  # expires: `expired` is still valid for the grace
    late = make_command(OP, 1, OpCommand.RESET, 0, OpTarget.PLANT, expired, KEY)
    v = inbox.judge(late, 1010 * ms)
    assert v is not None and v.accepted and inbox.answered == expired
    again = inbox.judge(make_command(OP, 2, OpCommand.RESET, 0, OpTarget.PLANT, expired, KEY),
                        1020 * ms)  # the same answer once more: stale
    assert again is not None and again.refusal == Refusal.STALE_NONCE
    assert inbox.answered == expired
    current = inbox.nonces.current
    v = inbox.judge(make_command(OP, 3, OpCommand.RESET, 0, OpTarget.PLANT, current, KEY),
                    1030 * ms)
    assert v is not None and v.accepted and inbox.answered == current


def test_inbox_keeps_the_last_refusal_and_counts_only_refusals_of_its_own_commands() -> None:
    inbox = OperatorInbox(OP, KEY, OpTarget.PLANT, 0)
    t = 0

    def judge(counter: int, command: OpCommand, target: OpTarget = OpTarget.PLANT,
              key: bytes | None = None, corrupt: bool = False):
        nonlocal t
        t += 1_000_000
        frame = bytearray(make_command(OP, counter, command, 0, target, inbox.nonces.current,
                                       key))
        if corrupt:
            frame[5] ^= 0x01
        return inbox.judge(bytes(frame), t)

    v = judge(1, OpCommand.RESET)  # no MAC
    assert v is not None and not v.accepted
    assert (inbox.last_refusal, inbox.refusals) == (Refusal.NOT_AUTHENTICATED, 1)
    v = judge(2, OpCommand.RESET, key=bytes(16))  # another key
    assert v is not None and not v.accepted
    assert (inbox.last_refusal, inbox.refusals) == (Refusal.BAD_MAC, 2)
    v = judge(3, OpCommand.RESET, OpTarget.CONTROLLER, KEY)  # the other node's: not a refusal
    assert v is not None and not v.for_us and not v.accepted
    assert (inbox.last_refusal, inbox.refusals) == (Refusal.BAD_MAC, 2)
    assert judge(4, OpCommand.RESET, corrupt=True) is None  # fails the CRC: not judged
    assert (inbox.last_refusal, inbox.refusals) == (Refusal.BAD_MAC, 2)
    v = judge(5, OpCommand.RESET, key=KEY)
    assert v is not None and v.accepted and v.command == OpCommand.RESET
    assert (inbox.last_refusal, inbox.refusals) == (Refusal.NONE, 2)
    v = judge(6, OpCommand.ESTOP)  # stopping needs no key
    assert v is not None and v.accepted
    assert (inbox.last_refusal, inbox.refusals) == (Refusal.NONE, 2)


def test_no_new_nonce_shares_its_low_byte_with_the_verdicts_hint(monkeypatch) -> None:
    """The *_VERDICT frames carry the low byte of the nonce the last judged command answered
    (0 before any).  A new nonce with that low byte made the verdicts still about the old one
    look like ours with a bad MAC to a tool answering the new one: a false FORGED (a CiA 402
    bus test, RESET answering nonce 3653311744, low byte 0, while the verdicts carried 0).
    The draws are forced to collide here: each colliding one is drawn again."""
    from uwarm_common import secoc

    draws = iter([0x1234_5600, 0x1234_5601,  # the first collides with the initial hint 0
                  0xAAAA_AA01, 0xAAAA_AA02,  # after the RESET answering ...01: 01 collides
                  0xBBBB_BB01, 0xBBBB_BB03])  # the expiry tick: 01 again refused
    monkeypatch.setattr(secoc, "new_nonce", lambda: next(draws))
    ms = 1_000_000
    inbox = OperatorInbox(OP, KEY, OpTarget.PLANT, 0)
    assert inbox.nonces.current == 0x1234_5601
    v = inbox.judge(make_command(OP, 1, OpCommand.RESET, 0, OpTarget.PLANT, 0x1234_5601, KEY),
                    ms)
    assert v is not None and v.accepted and inbox.answered == 0x1234_5601
    assert inbox.nonces.current == 0xAAAA_AA02
    assert inbox.nonces.tick(2000 * ms) == 0xBBBB_BB03
