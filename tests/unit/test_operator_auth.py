"""``uwarm-hil operator`` with a key, against a minimal challenge-publishing node in-process
(python-can's virtual bus): accepted, refused with the node's reason, key file refused."""

from __future__ import annotations

import threading

import can
import pytest

from uwarm_common.codec import Receiver, Transmitter, load_codec
from uwarm_common.protocol import OpCommand, OpTarget, Refusal, State
from uwarm_common.secoc import CommandVerifier, NonceSource
from uwarm_common.verdict import VerdictFrames
from uwarm_hil.cli import main as cli_main

CODEC = load_codec()
KEY = bytes(range(16))


class ChallengeNode(threading.Thread):
    """Publishes CONTROLLER_CHALLENGE + CONTROLLER_STATUS + CONTROLLER_VERDICT every 10 ms
    and judges commands."""

    def __init__(self, channel: str, key: bytes | None, stale_first: bool = False) -> None:
        """``stale_first``: the nonce changes before the first MAC'd command arrives (a
        tool or node held up past the nonce's life): that one is STALE_NONCE."""
        super().__init__(daemon=True)
        self.stale_first = stale_first
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.verifier = CommandVerifier(CODEC["OPERATOR_COMMAND"], key, OpTarget.CONTROLLER)
        self.rx = Receiver(CODEC["OPERATOR_COMMAND"], None, 100_000_000)
        self.nonces = NonceSource(0)
        self.refusal, self.state = Refusal.NONE, State.READY
        self.stop = threading.Event()
        self.tx_ch, self.tx_st = Transmitter(CODEC["CONTROLLER_CHALLENGE"]), \
            Transmitter(CODEC["CONTROLLER_STATUS"])
        self.verdict = VerdictFrames(CODEC, "CONTROLLER_VERDICT", key)

    def run(self) -> None:
        ch, st = self.tx_ch.codec, self.tx_st.codec
        while not self.stop.is_set():
            msg = self.bus.recv(timeout=0.01)
            if msg is not None and msg.arbitration_id == CODEC["OPERATOR_COMMAND"].frame_id:
                if self.stale_first:
                    self.stale_first = False
                    self.nonces.rotate(0)
                v = self.verifier.verify(msg.data, self.nonces.current, self.nonces.previous)
                if v.for_us and v.command in (OpCommand.ENABLE, OpCommand.RESET):
                    self.refusal = v.refusal
                    if v.accepted and v.command == OpCommand.ENABLE:
                        self.state = State.ACTIVE
                    self.verdict.answered = v.nonce  # as the nodes' OperatorGate.answered
                    self.nonces.rotate(0)
            self.tx_ch.values[ch.index("CtrlChallenge_Nonce")] = self.nonces.current
            self.tx_ch.values[ch.index("CtrlChallenge_LastRefusal")] = self.refusal
            self.tx_st.values[st.index("CtrlStatus_State")] = self.state
            for tx in (self.tx_ch, self.tx_st):
                self.bus.send(can.Message(arbitration_id=tx.codec.frame_id,
                                          is_extended_id=False, data=tx.pack()))
            vf = self.verdict
            vf.values[vf.index("State")] = self.state
            vf.values[vf.index("LastRefusal")] = self.refusal
            self.bus.send(can.Message(arbitration_id=vf.codec.frame_id, is_extended_id=False,
                                      data=bytes(vf.pack())))
        self.bus.shutdown()


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "op.key"
    path.write_text(KEY.hex())
    path.chmod(0o600)
    return path


@pytest.fixture
def no_key_env(monkeypatch) -> None:
    """No $UWARM_KEY_FILE: the tool sends its commands unauthenticated."""
    monkeypatch.delenv("UWARM_KEY_FILE", raising=False)


def _against_node(channel: str, node_key: bytes | None, command: str, *options: str,
                  stale_first: bool = False) -> int:
    """`uwarm-hil operator COMMAND -i virtual -c CHANNEL OPTIONS` with a ChallengeNode
    answering on that channel; the tool's exit code."""
    node = ChallengeNode(channel, node_key, stale_first)
    node.start()
    try:
        return cli_main(["operator", command, "-i", "virtual", "-c", channel, *options])
    finally:
        node.stop.set()
        node.join()


def _run(node_key: bytes, key_file, capsys, channel: str) -> tuple[int, str]:
    code = _against_node(channel, node_key, "enable", "--key-file", str(key_file),
                         "--timeout", "2")
    return code, capsys.readouterr().out


def test_authenticated_enable_is_accepted_and_the_state_printed(key_file, capsys) -> None:
    code, out = _run(KEY, key_file, capsys, "op-ok")
    assert code == 0
    assert "ENABLE accepted by the controller" in out and "controller: ACTIVE" in out


def test_an_answer_too_late_for_its_nonce_is_said_and_answered_again(key_file, capsys
                                                                    ) -> None:
    """Issue 26 (STALE_NONCE): the node's verdict about the stale answer is found (it is MAC'd
    to the nonce the command answered), said, and the command sent once more under the
    node's next nonce; before, the tool waited for a verdict that never came and exited 1."""
    code = _against_node("op-stale", KEY, "enable", "--key-file", str(key_file), "--timeout",
                         "2", stale_first=True)
    out, err = capsys.readouterr()
    assert code == 0, out + err
    assert "ENABLE refused by the controller: STALE_NONCE (its nonce changed before this " \
           "answer arrived); answering its next nonce" in err
    assert "ENABLE accepted by the controller" in out and "controller: ACTIVE" in out


def test_a_node_with_another_key_cannot_give_a_verified_verdict(key_file, capsys) -> None:
    """It refuses (BAD_MAC), but its verdict's MAC is made with its key, not ours: the tool
    cannot tell it from a forger, says so, and exits 1."""
    code, out = _run(bytes(16), key_file, capsys, "op-bad")
    assert code == 1 and "FORGED CONTROLLER_VERDICT frame(s) about this command" in out
    assert "accepted" not in out


def test_a_group_readable_key_file_is_refused_with_exit_2(key_file, capsys) -> None:
    key_file.chmod(0o640)
    code = cli_main(["operator", "enable", "-i", "virtual", "-c", "op-perm",
                     "--key-file", str(key_file)])
    err = capsys.readouterr().err
    assert code == 2 and "accessible by group/others (mode 0640)" in err
    assert len(err.strip().splitlines()) == 1


def test_an_unauthenticated_enable_to_a_keyed_controller_says_refused_and_exits_1(
        capsys, no_key_env) -> None:
    """Issue 26: it was ignored and the tool exited 0."""
    code = _against_node("op-nokey", KEY, "enable", "--timeout", "1")
    err = capsys.readouterr().err
    assert code == 1, err
    assert "ENABLE refused by the controller: NOT_AUTHENTICATED (it stays READY); the " \
           "controller checks a key: give --key-file FILE or $UWARM_KEY_FILE" in err


def test_an_unauthenticated_enable_to_an_unkeyed_controller_is_carried_out(
        capsys, no_key_env) -> None:
    code = _against_node("op-open", None, "enable", "--timeout", "2")
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "controller: ACTIVE" in captured.out


def test_an_unauthenticated_reset_to_a_keyed_controller_already_ready_says_refused(
        capsys, no_key_env) -> None:
    """Issue 26: the controller stays READY (what a RESET asks for) and refuses it
    NOT_AUTHENTICATED; the tool printed "controller: READY" and exited 0."""
    code = _against_node("op-reset-nokey", KEY, "reset", "--timeout", "1")
    err = capsys.readouterr().err
    assert code == 1, err
    assert "RESET refused by the controller: NOT_AUTHENTICATED (it stays READY); the " \
           "controller checks a key" in err


def test_a_command_nobody_confirms_exits_1_and_says_so(capsys, no_key_env) -> None:
    """No controller on the bus: the ESTOP went out, nobody answered; it exited 0."""
    code = cli_main(["operator", "estop", "-i", "virtual", "-c", "op-nobody", "--timeout",
                     "0.2"])
    err = capsys.readouterr().err
    assert code == 1
    assert "ESTOP: no CONTROLLER_STATUS within 0.2 s: not confirmed (is a controller on " \
           "this bus?)" in err
