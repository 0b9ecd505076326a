"""The console's model: what the page gets from frames (min/max buckets, the reference,
rates, rejections), decoded by the project's codec and stream observer."""

from __future__ import annotations

import math

import can
import pytest

from uwarm_common.codec import load_codec
from uwarm_common.frames import make_challenge_frame, make_feedback_frame, make_torque_frame
from uwarm_common.protocol import State
from uwarm_hil.console.live import Bucket, LiveModel

EPOCH = 0x1234


@pytest.fixture(scope="module")
def codec():
    return load_codec()


def msg(codec, name: str, data: bytes, t: float) -> can.Message:
    return can.Message(arbitration_id=codec[name].frame_id, data=data, timestamp=t,
                       is_extended_id=False)


def synced(codec) -> LiveModel:
    """A model that has seen both nodes' challenge frames (the bound streams' epochs)."""
    model = LiveModel(codec)
    for name in ("CONTROLLER_CHALLENGE", "PLANT_CHALLENGE"):
        model.feed(msg(codec, name, make_challenge_frame(codec, name, 0, EPOCH), 0.0))
    return model


def bound_freshness(k: int) -> int:
    return (EPOCH << 4) + k  # epoch above the 4-bit counter; it carries on as the counter wraps


def torque(codec, k: int, tau1: float, tau2: float, enable: bool, t: float) -> can.Message:
    return msg(codec, "TORQUE_COMMAND",
               make_torque_frame(codec, k % 16, tau1, tau2, enable, freshness=bound_freshness(k)),
               t)


def test_bucket_keeps_the_extremes_and_empties() -> None:
    b = Bucket()
    assert b.take() is None
    for v in (0.5, -2.0, 7.0, 1.0):
        b.add(v)
    assert b.take() == [-2.0, 7.0]
    assert b.take() is None


def test_a_one_frame_spike_survives_decimation(codec) -> None:
    """Between two ticks 50 torque frames, one of them a spike: the bucket's max is it."""
    model = synced(codec)
    for k in range(50):
        model.feed(torque(codec, k, 12.5 if k == 23 else 1.0, -1.0, True, 1.0 + k * 1e-3))
    series = model.tick(0.0)["series"]
    assert series["tau1"] == [1.0, 12.5]
    assert series["tau2"] == [-1.0, -1.0]
    assert model.tick(0.1)["series"]["tau1"] is None  # nothing new: no point, not a repeat


def test_zero_torque_run_and_spacing(codec) -> None:
    model = synced(codec)
    times = [1.0, 1.001, 1.0025, 1.0035]
    for k, t in enumerate(times):
        model.feed(torque(codec, k, 0.0 if k >= 2 else 3.0, 0.0, k < 2, t))
    assert model.zero_torque_since == times[2]
    up = model.tick(0.0)
    lo, hi = up["series"]["period_ms"]
    assert lo == pytest.approx(1.0) and hi == pytest.approx(1.5)
    assert sum(up["hist"]["counts"]) == len(times)  # each frame's lateness, rolling


def test_lateness_on_the_grid_and_frames_lost_on_the_bus(codec) -> None:
    """Frames on a 1 ms grid, one 0.7 ms late, one missing: the lateness histogram has the
    late frame in its 0.7 ms bin and the rest in the first; one frame lost."""
    model = synced(codec)
    ks = [k for k in range(40) if k != 30]  # frame 30 never came
    for k in ks:
        model.feed(torque(codec, k, 1.0, 1.0, True, 5.0 + k * 1e-3 + (7e-4 if k == 20 else 0)))
    up = model.tick(0.0)
    lo, hi = up["series"]["late_ms"]
    assert lo == pytest.approx(0.0, abs=1e-6) and hi == pytest.approx(0.7, abs=1e-6)
    counts = up["hist"]["counts"]
    assert counts[7] == 1 and counts[0] == len(ks) - 1 and up["hist"]["lost"] == 1
    assert up["series"]["lost"] == [0, 1]


def test_cia402_drives_are_shown_and_their_pdos_not_read_as_dbc_messages(codec) -> None:
    """A drive's TPDO1 (statusword 0x0627: OPERATION_ENABLED), a heartbeat (operational), an
    EMCY; an RPDO1 on the ID the DBC profile's CONTROLLER_SURFACE has is not rejected."""
    model = LiveModel(codec)
    tpdo = (0x0627).to_bytes(2, "little") + bytes(4) + (250).to_bytes(2, "little", signed=True)
    for fid, data in ((0x181, tpdo), (0x701, b"\x05"), (0x082, b"\x10\x23" + bytes(6)),
                      (0x201, bytes(8))):
        model.feed(can.Message(arbitration_id=fid, data=data, is_extended_id=False,
                               timestamp=1.0))
    up = model.tick(0.0)
    assert up["profile"] == "cia402" and up["rejected"] == {}
    assert up["drives"][0] == {"statusword": "0x0627", "state": "OPERATION_ENABLED",
                               "torque_permille": 250, "nmt": "OPERATIONAL"}
    assert up["drives"][1] == {"emcy": "0x2310"}
    assert LiveModel(codec).tick(0.0)["drives"] is None  # not shown on a DBC-profile bus


def test_reference_is_angle_plus_error(codec) -> None:
    """e = ref - q (controller/laws): the page's reference is q from the last feedback + e."""
    model = synced(codec)
    counts = codec.encoder_counts_per_rev("ENCODER_FEEDBACK", "Encoder_Joint1")
    fb = make_feedback_frame(codec, 1, counts // 8, -counts // 4, freshness=bound_freshness(1))
    model.feed(msg(codec, "ENCODER_FEEDBACK", fb, 1.0))
    tr = codec["CONTROLLER_TRACKING"]
    values = [0.0] * len(tr.signal_names)
    values[tr.index("CtrlTracking_E1")], values[tr.index("CtrlTracking_E2")] = 0.01, -0.02
    data = bytearray(tr.length)
    tr.encode(values, data)
    model.feed(msg(codec, "CONTROLLER_TRACKING", bytes(data), 1.0))
    series = model.tick(0.0)["series"]
    assert series["q1"][0] == pytest.approx(math.pi / 4)
    assert series["ref1"][0] == pytest.approx(math.pi / 4 + 0.01)
    assert series["ref2"][0] == pytest.approx(-math.pi / 2 - 0.02)
    assert series["e1"][0] == pytest.approx(10.0) and series["e2"][0] == pytest.approx(-20.0)


def test_status_state_and_rejections_by_reason(codec) -> None:
    model = synced(codec)
    st = codec["CONTROLLER_STATUS"]
    values = [0.0] * len(st.signal_names)
    values[st.index("CtrlStatus_State")] = State.FAULT
    values[st.index("CtrlStatus_FaultReason")] = 9  # TRACKING_LIMIT
    values[st.index("CtrlStatus_Overruns")] = 7
    data = bytearray(st.length)
    st.encode(values, data)
    model.feed(msg(codec, "CONTROLLER_STATUS", bytes(data), 1.0))
    bad = bytearray(data)
    bad[3] ^= 0xFF  # the CRC no longer matches
    model.feed(msg(codec, "CONTROLLER_STATUS", bytes(bad), 1.01))
    model.feed(msg(codec, "TORQUE_COMMAND", b"\x00" * 8, 1.02))  # a torque frame, bad CRC
    up = model.tick(0.0)
    assert (up["status"]["state"], up["status"]["fault"], up["status"]["missed"]) == \
        ("FAULT", "TRACKING_LIMIT", 7)
    assert up["rejected"] == {"CONTROLLER_STATUS:BAD_CRC": 1, "TORQUE_COMMAND:BAD_CRC": 1}


def test_rates_per_id_over_a_second(codec) -> None:
    model = synced(codec)
    model.tick(10.0)  # the rate window starts here
    for k in range(200):
        model.feed(torque(codec, k, 1.0, 1.0, True, 10.0 + k * 1e-3))
    up = model.tick(12.0)
    assert up["rates"]["0x100 TORQUE_COMMAND"] == pytest.approx(100.0)
    assert up["bus_load"] > 0


def test_secured_fd_frames_switch_the_model_and_show_their_mac_verdicts() -> None:
    """A CAN FD frame: the secured profile's DBC from then on; with the frame key the page
    gets each stream's verdicts: authentic frames accepted, one MAC'd with another key
    BAD_MAC; without the key the page says the frames are not verified."""
    from uwarm_common.secured import SecuredTransmitter, node_clock_us
    from uwarm_hil.replay.fd import secured_codec

    fd = secured_codec()
    tq = fd["TORQUE_COMMAND"]
    key, other = bytes(range(16)), bytes(range(1, 17))
    good = SecuredTransmitter(tq, key, clock_us=node_clock_us)
    forged = SecuredTransmitter(tq, other, clock_us=node_clock_us)
    model = LiveModel(load_codec(), key=key)
    assert model.tick(0.0)["auth"] is None  # a classic bus: nothing to show
    for k, tx in enumerate([good] * 5 + [forged]):
        tx.counter = k % tq.counter_modulus
        model.feed(can.Message(arbitration_id=tq.frame_id, data=bytes(tx.pack()), is_fd=True,
                               is_extended_id=False, timestamp=1.0 + k * 1e-3))
    auth = model.tick(0.0)["auth"]
    assert model.profile == "secured FD" and auth["verified"] is True
    assert auth["TORQUE_COMMAND"]["accepted"] == 5 and auth["TORQUE_COMMAND"]["BAD_MAC"] == 1
    unkeyed = LiveModel(load_codec())
    unkeyed.feed(can.Message(arbitration_id=tq.frame_id, data=bytes(good.pack()), is_fd=True,
                             is_extended_id=False, timestamp=2.0))
    assert unkeyed.tick(0.0)["auth"]["verified"] is False


def test_no_lateness_in_a_lockstep_run(codec) -> None:
    """The plant says lockstep: frames come as the exchange paces them, late on no grid."""
    from uwarm_common.codec import Transmitter

    status = Transmitter(codec["PLANT_STATUS"])  # CRC and counter as the plant sends it
    status.values[codec["PLANT_STATUS"].index("PlantStatus_Lockstep")] = 1
    model = synced(codec)
    for k in range(20):  # the first frames come before the plant's first status
        model.feed(torque(codec, k, 1.0, 1.0, True, 5.0 + k * 7e-3))
        if k == 9:
            model.feed(msg(codec, "PLANT_STATUS", bytes(status.pack()), 5.0 + k * 7e-3))
    up = model.tick(0.0)
    assert up["hist"]["lockstep"] and sum(up["hist"]["counts"]) == 0
    assert up["series"]["late_ms"] is None and up["series"]["tau1"] == [1.0, 1.0]
