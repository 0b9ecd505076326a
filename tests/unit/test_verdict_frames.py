"""CONTROLLER_VERDICT / PLANT_VERDICT: the node's answer, MAC'd to the nonce it judged."""

from __future__ import annotations

import cantools

from uwarm_common.codec import DBC_PATH, load_codec
from uwarm_common.protocol import Refusal, State
from uwarm_common.verdict import VerdictFrames

CODEC = load_codec()
KEY = bytes(range(16))


def _node_verdict(state: State, refusal: Refusal, nonce: int) -> bytes:
    vf = VerdictFrames(CODEC, "CONTROLLER_VERDICT", KEY)
    vf.answered = nonce
    vf.values[vf.index("State")] = state
    vf.values[vf.index("LastRefusal")] = refusal
    return bytes(vf.pack())


def test_the_tool_verifies_the_nodes_answer_about_its_nonce() -> None:
    tool = VerdictFrames(CODEC, "CONTROLLER_VERDICT", KEY)
    out = [0.0] * len(tool.codec.signals)
    frame = _node_verdict(State.ACTIVE, Refusal.NONE, 0x12345678)
    assert tool.check(frame, 0x12345678, out) == "verified"
    assert int(out[tool.index("State")]) == State.ACTIVE
    assert tool.check(frame, 0x12345600 | 0x11, out) == "other"  # about another command
    # same hint byte, another nonce: an old verdict replayed is not about ours
    assert tool.check(frame, 0xAAAAAA78, out) == "forged"


def test_a_changed_field_or_another_key_fails_the_mac() -> None:
    tool = VerdictFrames(CODEC, "CONTROLLER_VERDICT", KEY)
    out = [0.0] * len(tool.codec.signals)
    refused = _node_verdict(State.READY, Refusal.FEEDBACK_NOT_FRESH, 99)
    # a forger rewrites the refusal and the state, keeping the node's MAC, valid CRC
    values = [0.0] * len(tool.codec.signals)
    tool.codec.decode(refused, values)
    values[tool.index("State")] = State.ACTIVE
    values[tool.index("LastRefusal")] = Refusal.NONE
    forged = bytearray(8)
    tool.codec.encode(values, forged)
    assert tool.check(bytes(forged), 99, out) == "forged"
    other = VerdictFrames(CODEC, "CONTROLLER_VERDICT", bytes(16))
    other.answered = 99
    assert tool.check(bytes(other.pack()), 99, out) == "forged"
    assert tool.check(bytes(8), 99, out) == "bad"


def test_the_mac_ignores_the_alive_counter_and_is_computed_once_per_verdict() -> None:
    vf = VerdictFrames(CODEC, "CONTROLLER_VERDICT", KEY)
    vf.answered = 7
    vf.values[vf.index("State")] = State.READY
    macs = {bytes(vf.pack())[4:8] for _ in range(20)}
    assert len(macs) == 1
    assert vf.index("MAC") >= 0 and vf._cached[0] == 7


def test_cantools_reads_the_verdict_frames() -> None:
    db = cantools.database.load_file(str(DBC_PATH))
    frame = _node_verdict(State.FAULT, Refusal.STATE_FORBIDS, 0x55)
    decoded = db.get_message_by_name("CONTROLLER_VERDICT").decode(frame)
    assert str(decoded["CtrlVerdict_State"]) == "FAULT"
    assert str(decoded["CtrlVerdict_LastRefusal"]) == "STATE_FORBIDS"
    assert decoded["CtrlVerdict_NonceHint"] == 0x55
