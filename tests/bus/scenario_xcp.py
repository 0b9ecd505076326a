"""pyxcp (a master nobody here wrote) against the controller's XCP slave, in lockstep.

Run inside an isolated namespace (the test does): ``scenario_xcp.py OUT``.  Starts the
controller with ``--xcp`` (waiting in READY: calibration outside ACTIVE) and the plant, one
operator key for both; records the bus.  Then pyxcp: CONNECT, GET_ID (the name, then the
A2L itself), unlock with a key computed here from the seed (AES-CMAC via ``cryptography``),
N1 read at the address the uploaded A2L gives, a new N1 downloaded (both joints, one block),
a write outside N1's limits.  The operator enables the pair (``uwarm-hil operator enable``);
a parameter that is not live-safe is refused then.  DAQ: the angles and the cycle on the
10 ms event and on the 1 kHz event, and eight signals at 1 kHz, which the bus budget must
refuse.  Prints one JSON object; the test judges it.
"""

from __future__ import annotations

import json
import logging
import re
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can

sys.path.insert(0, str(Path(__file__).parent))
from scenario_operator_cli import StatusWatch  # noqa: E402
from scenario_support import (  # noqa: E402
    Recording,
    lockstep_pair,
    operator_key_env,
    roomy_receive_buffer,
    stop_processes,
    wait_until,
)

from uwarm_common.bus import open_bus  # noqa: E402
from uwarm_common.protocol import State  # noqa: E402
from uwarm_common.udp_filters import filter_ids  # noqa: E402

PY = sys.executable
BUS = ["-i", "udp_multicast"]
MASTER_ID, SLAVE_ID = 0x7E0, 0x7E1


def key_function(key: bytes):  # type: ignore[no-untyped-def]
    """The seed-and-key rule as the slave documents it, computed independently here."""
    from cryptography.hazmat.primitives import cmac
    from cryptography.hazmat.primitives.ciphers import algorithms

    def compute(resource: int, seed: bytes) -> bytes:
        c = cmac.CMAC(algorithms.AES(key))
        c.update(b"uwarm-xcp-unlock" + bytes((resource,)) + bytes(seed))
        return c.finalize()[:6]
    return compute


class DaqCollector(can.Listener):
    """DTOs on the slave's ID (PID < 0xFC), with the time they came."""

    def __init__(self) -> None:
        self.frames: list[tuple[float, bytes]] = []

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == SLAVE_ID and msg.data and msg.data[0] < 0xFC:
            self.frames.append((time.monotonic(), bytes(msg.data)))


def angle_samples(frames: list[bytes], first_pid: int) -> dict[int, tuple[float, float]]:
    """cycle -> (q1, q2) from the DTOs of a list [cycle], [q1], [q2] (PIDs first_pid..+2)."""
    out: dict[int, tuple[float, float]] = {}
    parts: list[bytes] = []
    for dto in frames:
        if dto[0] == first_pid:
            parts = [dto]
        elif parts and dto[0] == parts[-1][0] + 1:
            parts.append(dto)
            if len(parts) == 3:
                out[struct.unpack_from("<I", parts[0], 1)[0]] = (
                    struct.unpack_from("<f", parts[1], 1)[0],
                    struct.unpack_from("<f", parts[2], 1)[0])
    return out


def a2l_address(a2l: str, kind: str, name: str) -> int:
    if kind == "CHARACTERISTIC":
        m = re.search(rf"/begin CHARACTERISTIC {name} \"[^\"]*\" \w+ (0x[0-9A-Fa-f]+)", a2l)
    else:
        m = re.search(rf"/begin MEASUREMENT {name} .*?ECU_ADDRESS (0x[0-9A-Fa-f]+)", a2l,
                      re.S)
    assert m is not None, name
    return int(m.group(1), 16)


def refused_code(call) -> int | str | None:  # type: ignore[no-untyped-def]
    """pyxcp raises (its SystemExit) on a negative response: the XCP error code it carries,
    or what it raised instead (ERR_ACCESS_LOCKED: the standard's pre-action, "unlock the
    slave", which pyxcp does not implement); None when the call went through."""
    try:
        call()
    except Exception as exc:  # noqa: BLE001 - pyxcp's refusal is its own SystemExit
        code = getattr(exc, "error_code", None)
        return int(code) if code is not None else f"{type(exc).__name__}: {exc}"
    return None


def main() -> int:
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    key, env = operator_key_env(out)
    watch, daq = StatusWatch(), DaqCollector()
    rec = Recording(out, watch, daq)
    common = [*BUS, "--lockstep", "--no-realtime", "--run-dir", str(out)]
    ctrl, plant = lockstep_pair(common, env, "--xcp")
    result: dict[str, Any] = {}
    master_bus = open_bus(interface="udp_multicast")
    filter_ids(master_bus, (SLAVE_ID,))  # pyxcp reads in Python: the slave's frames only
    roomy_receive_buffer(master_bus)
    try:
        result["ready"] = wait_until(lambda: watch.state == State.READY, 60)
        def enable() -> None:  # the operator's ENABLE, as a separate process with the key
            subprocess.run([PY, "-m", "uwarm_hil.cli", "operator", "enable", *BUS,
                            "--timeout", "3"], env=env, capture_output=True, timeout=120)
            result["active"] = wait_until(lambda: watch.state == State.ACTIVE, 60)

        result.update(drive(master_bus, key, out, daq, enable))
    finally:
        stop_processes(ctrl, plant)
        rec.close()
        master_bus.shutdown()
    result["controller_stderr"] = ctrl.stderr.read()[-500:] if ctrl.stderr else ""
    print(json.dumps(result))
    return 0


def connect(x: Any, attempts: int = 3) -> tuple[Any, int]:
    """CONNECT, again if pyxcp gave up: on a loaded host its reader thread can fall behind
    the pair's traffic and lose an answer (pyxcp itself retries each attempt)."""
    for n in range(1, attempts + 1):
        try:
            return x.connect(), n
        except Exception:  # noqa: BLE001 - pyxcp's timeout after its own retries
            if n == attempts:
                raise
    raise AssertionError("unreachable")


def drive(master_bus: can.BusABC, key: bytes, out: Path, daq: DaqCollector,
          before_daq: Any = None) -> dict[str, Any]:
    """Calibration in the state the pair is in; ``before_daq`` (e.g. ENABLE) before DAQ."""
    from pyxcp.config import create_application_from_config
    from pyxcp.master import Master

    app = create_application_from_config(
        {"Transport": {"layer": "CAN", "CAN": {"can_id_master": MASTER_ID,
                                               "can_id_slave": SLAVE_ID}}},
        log_level=logging.ERROR)
    r: dict[str, Any] = {}
    with Master("can", config=app, transport_layer_interface=master_bus) as x:
        x.seed_n_key_function = key_function(key)
        conn, r["connect_attempts"] = connect(x)
        r["max_cto"], r["calpag"] = conn.maxCto, bool(conn.resource.calpag)
        r["name"] = x.identifier(1)
        a2l = x.identifier(4)
        r["a2l_chars"] = len(a2l)
        from controller.config import ControllerConfig
        from controller.xcp.a2l import a2l_text

        r["a2l_is_the_generated_one"] = a2l == a2l_text(ControllerConfig())
        (out / "uploaded.a2l").write_text(a2l)
        n1 = a2l_address(a2l, "CHARACTERISTIC", "N1")
        r["locked_before"] = x.getCurrentProtectionStatus()["calpag"]
        r["write_locked"] = refused_code(lambda: (x.setMta(n1), x.download(b"\0\0\0\0")))
        x.cond_unlock("calpag")
        r["locked_after"] = x.getCurrentProtectionStatus()["calpag"]
        x.setMta(n1)
        r["n1_before"] = list(struct.unpack("<2f", x.upload(8)))
        new = struct.pack("<2f", 11.0, 3.0)
        x.setMta(n1)
        x.download(new[:6], block_mode_length=8)  # one block: both joints at one boundary
        x.downloadNext(new[6:], 2, last=True)
        r["n1_after"] = list(struct.unpack("<2f", x.shortUpload(8 - 1, n1)[:4]
                                           + x.shortUpload(4, n1 + 4)))
        log = out / "xcp_changes.csv"
        r["logged"] = wait_until(lambda: log.exists() and "N1[1]" in log.read_text(), 10)
        r["changes"] = log.read_text().splitlines() if log.exists() else []
        r["out_of_range"] = refused_code(lambda: (x.setMta(n1),
                                                  x.download(struct.pack("<f", 80.0))))
        x.setMta(n1)
        r["n1_after_refusal"] = list(struct.unpack("<2f", x.upload(8)))
        if before_daq is not None:
            before_daq()
            lam = a2l_address(a2l, "CHARACTERISTIC", "lambda")  # not live-safe: refused now
            r["lambda_in_active"] = refused_code(lambda: (x.setMta(lam),
                                                          x.download(struct.pack("<f", 5.0))))
        r.update(run_daq(x, a2l, daq))
        x.disconnect()
    return r


EIGHT = ("q1", "q2", "e1", "e2", "s1", "s2", "tau1", "tau2")


def run_daq(x: Any, a2l: str, daq: DaqCollector) -> dict[str, Any]:
    """List 0: cycle, q1, q2 on the 10 ms event; list 1: the same every cycle (1 kHz); list
    2: eight signals every cycle, which the bus budget must refuse beside the other two."""
    angles = [a2l_address(a2l, "MEASUREMENT", n) for n in ("cycle", "q1", "q2")]
    eight = [a2l_address(a2l, "MEASUREMENT", n) for n in EIGHT]
    lists = (angles, angles, eight)
    x.freeDaq()
    x.allocDaq(len(lists))
    for n, entries in enumerate(lists):
        x.allocOdt(n, len(entries))
    for n, entries in enumerate(lists):
        for odt in range(len(entries)):
            x.allocOdtEntry(n, odt, 1)
    for n, entries in enumerate(lists):
        for odt, address in enumerate(entries):
            x.setDaqPtr(n, odt, 0)
            x.writeDaq(0xFF, 4, 0, address)
    for n, event in enumerate((1, 0, 0)):  # event 1: 10 ms; 0: every cycle; no timestamps
        x.setDaqListMode(0, n, event, 1, 0)
    r: dict[str, Any] = {"first_pid_10ms": x.startStopDaqList(1, 0).firstPid}
    wait_until(lambda: sum(1 for _, f in daq.frames if f[0] == 0) >= 30, 60)
    r["first_pid_1ms"] = x.startStopDaqList(1, 1).firstPid
    wait_until(lambda: sum(1 for _, f in daq.frames if f[0] == 3) >= 500, 60)
    r["budget_refusal"] = refused_code(lambda: x.startStopDaqList(1, 2))
    x.startStopSynch(0)
    frames = list(daq.frames)
    r["daq_10ms"] = [f.hex() for _, f in frames if f[0] < 3]
    r["daq_1ms"] = [f.hex() for _, f in frames if 3 <= f[0] < 6]
    r["daq_eight"] = sum(1 for _, f in frames if f[0] >= 6)
    return r


if __name__ == "__main__":
    raise SystemExit(main())
