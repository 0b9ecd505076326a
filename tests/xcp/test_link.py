"""The slave in a lockstep pair (in process, virtual CAN): calibration at the cycle boundary,
its log, and DAQ against what the controller itself recorded."""

from __future__ import annotations

import csv
import math
import struct
from dataclasses import replace
from pathlib import Path

import can
import numpy as np
import pytest

from controller.xcp.memory import layout, measurement_address
from controller.xcp.slave import unlock_key
from tests.xcp import master as x
from tests.xcp.pair import CODEC, RX, TX, Pair, assert_same_torques
from tests.xcp.slave_fixture import KEY

NEW_N1 = (11.0, 3.0)  # float32-exact, inside N1's limits


def _key(resource: int, seed: bytes) -> bytes:
    return unlock_key(KEY, resource, seed)


def _address(pair: Pair, name: str) -> int:
    return next(c.address for c in layout(pair.ctrl.cfg) if c.name == name)


def _changes(run: Path) -> list[dict[str, str]]:
    with (run / "xcp_changes.csv").open() as f:
        return list(csv.DictReader(f))


def test_a_gain_downloaded_while_active_acts_from_the_next_cycle(tmp_path) -> None:
    """The run whose N1 changed over XCP equals, torque for torque, a run whose law was
    switched to that N1 by hand at the cycle the change log names; and it differs from the
    unchanged run from that cycle on."""
    a = Pair(tmp_path / "xcp")
    a.run_to(300)
    m = a.master
    m.connect()
    m.unlock(x.RESOURCE_CAL_PAG, _key)
    n1 = _address(a, "N1")
    m.download(n1, struct.pack("<2f", *NEW_N1))
    acked_at = a.ctrl.runner.cycles  # the acknowledgement was read by now
    a.run_to(800)
    a.close()
    changes = _changes(tmp_path / "xcp")
    assert [c["parameter"] for c in changes] == ["N1[0]", "N1[1]"]
    first = int(changes[0]["first_cycle"])
    assert all(int(c["first_cycle"]) == first and c["state"] == "ACTIVE" for c in changes)
    assert float(changes[0]["new"]) == NEW_N1[0]
    assert float(changes[0]["old"]) == a.ctrl.cfg.law.n1[0]
    assert first <= acked_at + 2  # in effect within 2 cycles of its acknowledgement

    trace = np.genfromtxt(tmp_path / "xcp" / "controller_trace.csv", delimiter=",",
                          names=True)
    t_first = float(trace["t"][trace["cycle"] == first][0])
    b = Pair(tmp_path / "by_hand", xcp=False)
    b.run_to_reference_time(t_first)
    core = b.ctrl.core
    core.use_params(replace(core.law_params, n1=NEW_N1))
    b.run_to(b.ctrl.runner.cycles + 800 - first)
    b.close()
    assert_same_torques(trace, tmp_path / "by_hand", t_first)
    c = Pair(tmp_path / "unchanged", xcp=False)
    c.run_to(800)
    c.close()
    unchanged = np.genfromtxt(tmp_path / "unchanged" / "controller_trace.csv", delimiter=",",
                              names=True)
    before, after = (trace[trace["t"] < t_first], trace[trace["t"] >= t_first][:5])
    ref = {round(t * 1e6): tau for t, tau in zip(unchanged["t"], unchanged["tau1"],
                                                 strict=True)}
    assert all(ref[round(t * 1e6)] == tau for t, tau in zip(before["t"], before["tau1"],
                                                          strict=True))
    assert any(ref[round(t * 1e6)] != tau for t, tau in zip(after["t"], after["tau1"],
                                                          strict=True))  # acts at once
    summary = a.ctrl.summary()["xcp"]
    assert summary["parameter_changes"] == 2 and summary["calibrations_applied"] == 1


def _bus_order(bus_log: Path) -> tuple[list[tuple[int, int]], int]:
    """bus.log's torque frames (raw joint values, in the bus's order) and how many of them
    came before the last command's positive response (the master's last frame, answered)."""
    tc = CODEC.database.get_message_by_name("TORQUE_COMMAND")
    torques: list[tuple[int, int]] = []
    last_command, ack = -1, -1
    for msg in can.LogReader(str(bus_log)):
        if msg.arbitration_id == tc.frame_id:
            v = tc.decode(msg.data, scaling=False)
            torques.append((int(v["TorqueCmd_Joint1"]), int(v["TorqueCmd_Joint2"])))
        elif msg.arbitration_id == RX:
            last_command, ack = len(torques), -1
        elif msg.arbitration_id == TX and msg.data[0] == x.RES and ack < 0 <= last_command:
            ack = len(torques)
    assert ack >= 0, "no answer to the last command on the bus"
    return torques, ack


def test_a_download_acts_on_the_bus_within_two_cycles_of_its_acknowledgement(tmp_path) -> None:
    """On the bus (bus.log), the DOWNLOAD's positive response, then the torque frames: the
    first one computed with the new N1 is at most the second after the response (one torque
    frame a cycle).  Which one that is: a run that downloaded the N1 it had (the same
    frames, the same cycles) sent the same torques up to it, and other torques from it."""
    orders = {}
    for name, n1 in (("new", NEW_N1), ("same", None)):
        a = Pair(tmp_path / name, record=True)
        a.run_to(300)
        a.master.connect()
        a.master.unlock(x.RESOURCE_CAL_PAG, _key)
        a.master.download(_address(a, "N1"), struct.pack("<2f", *(n1 or a.ctrl.cfg.law.n1)))
        a.run_to(a.ctrl.runner.cycles + 20)
        a.close()
        orders[name] = _bus_order(tmp_path / name / "bus.log")
    assert [c["parameter"] for c in _changes(tmp_path / "new")] == ["N1[0]", "N1[1]"]
    assert _changes(tmp_path / "same") == []  # the values it had: no change
    (new, new_ack), (same, same_ack) = orders["new"], orders["same"]
    assert new_ack == same_ack >= 290
    assert new[:new_ack] == same[:same_ack]  # nothing changed before the response
    after = [i for i, (t, u) in enumerate(zip(new[new_ack:], same[same_ack:], strict=False))
             if t != u]
    assert after, "the new N1 never changed a torque frame"
    assert after[0] < 2, f"the first torque frame with the new N1 is number {after[0] + 1} " \
        "after the acknowledgement"


def test_in_active_a_parameter_that_is_not_live_safe_is_refused(tmp_path) -> None:
    a = Pair(tmp_path / "run")
    a.run_to(50)
    m = a.master
    m.connect()
    m.unlock(x.RESOURCE_CAL_PAG, _key)
    with pytest.raises(x.Refused) as e:
        m.download(_address(a, "lambda"), struct.pack("<f", 5.0))
    assert e.value.code == x.ERR_WRITE_PROTECTED
    with pytest.raises(x.Refused) as e:
        m.download(_address(a, "N1"), struct.pack("<f", 60.0))
    assert e.value.code == x.ERR_OUT_OF_RANGE
    a.run_to(80)
    a.close()
    assert _changes(tmp_path / "run") == []
    assert a.ctrl.core.law.params == a.ctrl.cfg.law
    assert a.ctrl.summary()["xcp"]["refusals"] == 2


def test_outside_active_lambda_and_the_observer_change_and_copy_restores(tmp_path) -> None:
    a = Pair(tmp_path / "run", enable=False)  # READY: the torque is off
    a.run_to(20)
    m = a.master
    m.connect()
    m.unlock(x.RESOURCE_CAL_PAG, _key)
    m.download(_address(a, "lambda"), struct.pack("<2f", 8.0, 6.0))
    m.download(_address(a, "observer_bandwidth"), struct.pack("<f", 20.0))
    core = a.ctrl.core
    assert core.law.params.lam == (8.0, 6.0)
    r = math.exp(-2 * math.pi * 20.0 * core.period)  # the alpha-beta tracker's own rule
    assert core.velocity.alpha == pytest.approx(1 - r * r)
    m.ask(bytes((x.COPY_CAL_PAGE, 0, 1, 0, 0)))  # reference page -> working page
    assert core.law.params == a.ctrl.cfg.law
    a.run_to(40)
    a.close()
    names = [c["parameter"] for c in _changes(tmp_path / "run")]
    assert names == ["lambda[0]", "lambda[1]", "observer_bandwidth", "lambda[0]",
                     "lambda[1]", "observer_bandwidth"]


def test_daq_of_the_angles_every_cycle_equals_the_controllers_own_trace(tmp_path) -> None:
    a = Pair(tmp_path / "run")
    a.run_to(10)
    m = a.master
    m.connect()
    entries = [measurement_address(n) for n in ("cycle", "q1", "q2")]
    m.ask(bytes((x.FREE_DAQ,)))
    m.ask(bytes((x.ALLOC_DAQ, 0, 1, 0)))
    m.ask(bytes((x.ALLOC_ODT, 0, 0, 0, 3)))
    for odt in range(3):
        m.ask(bytes((x.ALLOC_ODT_ENTRY, 0, 0, 0, odt, 1)))
    for odt, address in enumerate(entries):
        m.ask(bytes((x.SET_DAQ_PTR, 0, 0, 0, odt, 0)))
        m.ask(x.write_daq(4, address))
    m.ask(bytes((x.SET_DAQ_LIST_MODE, 0, 0, 0, 0, 0, 1, 0)))  # event 0: every cycle
    first_pid = m.ask(bytes((x.START_STOP_DAQ_LIST, 1, 0, 0)))[1]
    a.run_to(400)
    m.ask(bytes((x.START_STOP_SYNCH, 0)))
    a.run_to(420)
    a.close()
    samples: dict[int, list[bytes]] = {}
    current: list[bytes] = []
    for _, dto in a.dtos:
        if dto[0] == first_pid:
            current = [dto]
            samples[struct.unpack_from("<I", dto, 1)[0]] = current
        else:
            current.append(dto)
    assert len(samples) >= 380
    trace = np.genfromtxt(tmp_path / "run" / "controller_trace.csv", delimiter=",",
                          names=True)
    by_cycle = {int(c): (q1, q2) for c, q1, q2 in zip(trace["cycle"], trace["q1"],
                                                        trace["q2"], strict=True)}
    compared = 0
    for cycle, (_c0, c1, c2) in samples.items():
        q1 = struct.unpack_from("<f", c1, 1)[0]
        q2 = struct.unpack_from("<f", c2, 1)[0]
        want = by_cycle[cycle]
        assert (q1, q2) == (np.float32(want[0]), np.float32(want[1]))
        compared += 1
    assert compared == len(samples)


def test_the_cycle_only_samples_and_the_dtos_follow_the_torque_frame(tmp_path) -> None:
    """DAQ of eight signals every cycle (the bus budget lifted): the cycle's hook sends no
    frame; each cycle's DTOs go out after its torque frame, before the next feedback is
    waited for, and carry that cycle's values."""
    a = Pair(tmp_path / "run")
    a.run_to(10)
    m = a.master
    m.connect()
    link = a.link
    assert link is not None
    link.slave.daq.budget_bits_per_s = 1e12
    names = ("cycle", "q1", "q2", "e1", "e2", "s1", "s2", "tau1")
    m.ask(bytes((x.FREE_DAQ,)))
    m.ask(bytes((x.ALLOC_DAQ, 0, 1, 0)))
    m.ask(bytes((x.ALLOC_ODT, 0, 0, 0, len(names))))
    for odt in range(len(names)):
        m.ask(bytes((x.ALLOC_ODT_ENTRY, 0, 0, 0, odt, 1)))
    for odt, name in enumerate(names):
        m.ask(bytes((x.SET_DAQ_PTR, 0, 0, 0, odt, 0)))
        m.ask(x.write_daq(4, measurement_address(name)))
    m.ask(bytes((x.SET_DAQ_LIST_MODE, 0, 0, 0, 0, 0, 1, 0)))
    first_pid = m.ask(bytes((x.START_STOP_DAQ_LIST, 1, 0, 0)))[1]
    sent: list[tuple[bool, int, bytes]] = []  # (in the hook, ID, data) as the controller sends
    in_hook = [False]
    send, hook = a.ctrl.bus.send, link.cycle

    def spy_send(msg: can.Message, timeout: float | None = None) -> None:
        sent.append((in_hook[0], msg.arbitration_id, bytes(msg.data)))
        send(msg, timeout)

    def spy_hook() -> None:
        in_hook[0] = True
        hook()
        in_hook[0] = False
    a.ctrl.bus.send = spy_send  # type: ignore[method-assign]
    link.cycle = spy_hook  # type: ignore[method-assign]
    a.run_to(a.ctrl.runner.cycles + 200)
    a.close()
    assert not [s for s in sent if s[0]], "the hook sent frames"
    torque_id = CODEC.database.get_message_by_name("TORQUE_COMMAND").frame_id
    trace = np.genfromtxt(tmp_path / "run" / "controller_trace.csv", delimiter=",",
                          names=True)
    tau1 = {int(c): t for c, t in zip(trace["cycle"], trace["tau1"], strict=True)}
    torques, checked = 0, 0  # torque frames since the last DTOs
    for i, (_, fid, data) in enumerate(sent):
        if fid == torque_id:
            torques += 1
        elif fid == TX and data[0] == first_pid:
            cycle = struct.unpack_from("<I", data, 1)[0]
            dtos = [d for _, f, d in sent[i:i + len(names)] if f == TX]
            assert [d[0] for d in dtos] == list(range(first_pid, first_pid + len(names)))
            assert torques == 1, cycle  # this cycle's torque frame, and only it, went first
            torques = 0
            if cycle in tau1:
                assert struct.unpack_from("<f", dtos[-1], 1)[0] == np.float32(tau1[cycle])
                checked += 1
    assert checked >= 190


def test_in_real_time_the_runners_after_sends_the_dtos_and_answers(tmp_path) -> None:
    """The real-time order (the runner: ... write, record, after): the cycle's ``record``
    samples and sends nothing; the node's ``after`` sends the DTOs, then answers a command
    that came in the cycle, and what it applies runs from the next cycle."""
    a = Pair(tmp_path / "run")
    a.run_to(10)
    m = a.master
    m.connect()
    m.unlock(x.RESOURCE_CAL_PAG, _key)
    link = a.link
    assert link is not None
    m.ask(bytes((x.FREE_DAQ,)))
    m.ask(bytes((x.ALLOC_DAQ, 0, 1, 0)))
    m.ask(bytes((x.ALLOC_ODT, 0, 0, 0, 2)))
    for odt in range(2):
        m.ask(bytes((x.ALLOC_ODT_ENTRY, 0, 0, 0, odt, 1)))
    for odt, name in enumerate(("cycle", "q1")):
        m.ask(bytes((x.SET_DAQ_PTR, 0, 0, 0, odt, 0)))
        m.ask(x.write_daq(4, measurement_address(name)))
    m.ask(bytes((x.SET_DAQ_LIST_MODE, 0, 0, 0, 0, 0, 1, 0)))
    first_pid = m.ask(bytes((x.START_STOP_DAQ_LIST, 1, 0, 0)))[1]
    a.run_to(a.ctrl.runner.cycles + 3)
    a._collect()
    sent: list[bytes] = []
    send = a.ctrl.bus.send

    def spy(msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == TX:
            sent.append(bytes(msg.data))
        send(msg, timeout)
    a.ctrl.bus.send = spy  # type: ignore[method-assign]
    ctrl = a.ctrl
    ctrl.record(ctrl.runner.times)  # a cycle's end: the torque frame is out
    assert sent == []
    for packet in (x.set_mta(_address(a, "N1")), x.download(4, struct.pack("<f", 12.0))):
        link.receive(can.Message(arbitration_id=RX, data=packet))  # came in the cycle
    ctrl.after(ctrl.clock())
    cycle = ctrl.runner.cycles
    assert [d[0] for d in sent] == [first_pid, first_pid + 1, x.RES, x.RES]  # DTOs first
    assert struct.unpack_from("<I", sent[0], 1)[0] == cycle
    a.close()
    changes = _changes(tmp_path / "run")
    assert [(c["parameter"], float(c["new"]), int(c["first_cycle"])) for c in changes] == [
        ("N1[0]", 12.0, cycle + 1)]  # the runner counts this cycle after ``after``


def test_daq_timestamps_are_each_cycles_wake_up_on_the_daq_clock(tmp_path) -> None:
    """A list in timestamp mode: its first ODT carries the cycle's wake-up in microseconds
    (controller_timing.csv's wake_ns of the cycle its values belong to), on the clock that
    GET_DAQ_CLOCK reads; a list without the mode bit carries none (timestamps are not FIXED:
    pyxcp then asks for them per list)."""
    a = Pair(tmp_path / "run")
    a.run_to(10)
    m = a.master
    m.connect()
    res = m.ask(bytes((x.GET_DAQ_RESOLUTION_INFO,)))
    assert res[5] & 0x07 == 4 and not res[5] & 0x08 and res[5] >> 4 == 3  # DWORD, 1 us
    m.ask(bytes((x.FREE_DAQ,)))
    m.ask(bytes((x.ALLOC_DAQ, 0, 2, 0)))
    for n in (0, 1):  # the standard's order: every ALLOC_ODT, then every ALLOC_ODT_ENTRY
        m.ask(bytes((x.ALLOC_ODT, 0, n, 0, 2)))
    for n in (0, 1):
        for odt in range(2):
            m.ask(bytes((x.ALLOC_ODT_ENTRY, 0, n, 0, odt, 1)))
    for n in (0, 1):
        m.ask(bytes((x.SET_DAQ_PTR, 0, n, 0, 0, 0)))
        m.ask(x.write_daq(1, measurement_address("state")))  # [PID, stamp, state]: 6 bytes
        m.ask(bytes((x.SET_DAQ_PTR, 0, n, 0, 1, 0)))
        m.ask(x.write_daq(4, measurement_address("cycle")))
    m.ask(bytes((x.SET_DAQ_LIST_MODE, 0x10, 0, 0, 0, 0, 1, 0)))  # list 0: timestamps
    m.ask(bytes((x.SET_DAQ_LIST_MODE, 0x00, 1, 0, 0, 0, 1, 0)))  # list 1: none
    for n in (0, 1):
        m.ask(bytes((x.START_STOP_DAQ_LIST, 1, n, 0)))
    clock_before = struct.unpack_from("<I", m.ask(bytes((x.GET_DAQ_CLOCK,))), 4)[0]
    a.run_to(200)
    clock_after = struct.unpack_from("<I", m.ask(bytes((x.GET_DAQ_CLOCK,))), 4)[0]
    m.ask(bytes((x.START_STOP_SYNCH, 0)))
    a.run_to(a.ctrl.runner.cycles + 5)  # cycles after the last GET_DAQ_CLOCK
    a.close()
    stamped: dict[int, int] = {}
    plain = 0
    pending: int | None = None
    for _, dto in a.dtos:
        if dto[0] == 0:
            assert len(dto) == 6
            pending = struct.unpack_from("<I", dto, 1)[0]
        elif dto[0] == 1 and pending is not None:
            stamped[struct.unpack_from("<I", dto, 1)[0]] = pending
            pending = None
        elif dto[0] == 2:
            assert len(dto) == 2  # [PID, state]: no stamp
            plain += 1
    assert len(stamped) >= 180 and plain >= 180
    with (tmp_path / "run" / "controller_timing.csv").open() as f:
        wake = {int(r["cycle"]): int(float(r["wake_ns"])) for r in csv.DictReader(f)}
    for cycle, stamp in stamped.items():
        assert stamp == (wake[cycle] // 1000) & 0xFFFFFFFF, cycle
    stamps = [stamped[c] for c in sorted(stamped)]

    def later(a: int, b: int) -> bool:  # b at or after a on the 32-bit microsecond clock
        return (b - a) % (1 << 32) < (1 << 31)
    assert all(later(p, q) for p, q in zip(stamps, stamps[1:], strict=False))
    # GET_DAQ_CLOCK, answered at some cycle's boundary, reads between two cycles' wake-ups
    wakes = [(wake[c] // 1000) & 0xFFFFFFFF for c in sorted(wake)]
    for clock in (clock_before, clock_after):
        assert any(later(p, clock) and later(clock, q) for p, q in zip(wakes, wakes[1:],
                                                                       strict=False))
