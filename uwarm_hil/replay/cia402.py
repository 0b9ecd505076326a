"""A CiA 402 run's bus.log as ``replay.Replay``: the PDOs decoded with the PDO DBC.

The profile's cycle on the bus: SYNC (counter 1..240), each drive's TPDO1 (statusword,
position actual, torque actual) answering it, then the master's RPDO1 per drive
(controlword, target torque in per-mille of the rated torque) and the next SYNC.  A feedback
row is a SYNC answered by both drives, numbered as the master numbers it (SYNC counter - 1);
a torque row is an RPDO1 to each drive, naming the last complete feedback row as the one it
answers (``echo``), enabled when both controlwords are ENABLE OPERATION.  PDOs carry no CRC
or counter: a frame whose length is not the mapping's is counted as rejected, nothing more
can be checked.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import canopen
import numpy as np

from uwarm_common import cia402
from uwarm_common.cia402 import DriveState, state_of
from uwarm_common.cia402_pdo import (
    EDS_PATH,
    NODE_IDS,
    PDO_DBC_PATH,
    RPDO1,
    SYNC_ID,
    SYNC_OVERFLOW,
    TPDO1,
    message_name,
)
from uwarm_common.codec import Status
from uwarm_common.plain_codec import PlainMessageCodec, load_plain_codec
from uwarm_hil.bus.buslog import messages_in_stamp_order


@dataclass(frozen=True)
class DriveScaling:
    rated_mnm: tuple[int, int]
    counts_per_rev: int


def drive_scaling(log: Path) -> DriveScaling:
    """What the master read from the drives (controller_summary.json next to the log), else
    the project EDS's defaults."""
    summary = log.parent / "controller_summary.json"
    if summary.exists():
        drives: dict[str, Any] = json.loads(summary.read_text()).get("frames", {}).get(
            "drives", {})
        if all(f"node{n}" in drives for n in NODE_IDS):
            d = [drives[f"node{n}"] for n in NODE_IDS]
            return DriveScaling((int(d[0]["rated_torque_mNm"]), int(d[1]["rated_torque_mNm"])),
                                int(d[0]["counts_per_rev"]))
    od: Any = canopen.import_od(str(EDS_PATH))
    rated = int(od[cia402.RATED_TORQUE].default)
    resolution: Any = od[cia402.ENCODER_RESOLUTION]
    return DriveScaling((rated, rated), int(resolution[1].default) // int(resolution[2].default))


def is_cia402_log(path: Path) -> bool:
    """The run's own record says so; without one, a SYNC and a TPDO1 in the first frames."""
    summary = path.parent / "controller_summary.json"
    if summary.exists():
        return bool(json.loads(summary.read_text()).get("profile") == "cia402")
    ids: set[int] = set()
    with can.LogReader(str(path)) as reader:
        for i, msg in enumerate(reader):
            ids.add(msg.arbitration_id)
            if i > 2000:
                break
    return SYNC_ID in ids and TPDO1.cob_base + NODE_IDS[0] in ids


def _decoded(codec: PlainMessageCodec, data: bytes | bytearray, values: list[float],
             rejected: dict[str, int]) -> bool:
    """The PDO decoded into ``values``; one of the wrong length is counted in ``rejected``."""
    if codec.decode(data, values) == Status.OK:
        return True
    key = f"{codec.name}:BAD_DLC"
    rejected[key] = rejected.get(key, 0) + 1
    return False


def read_cia402_log(path: str | Path) -> tuple[list[tuple[float, ...]], list[tuple[float, ...]],
                                               dict[str, int], int, DriveScaling]:
    """(feedback rows, torque rows, rejected, frames, scaling); columns as ``replay``'s."""
    log = Path(path)
    scaling = drive_scaling(log)
    pdo = load_plain_codec(PDO_DBC_PATH)
    tpdo = {pdo[message_name(TPDO1, j)].frame_id: (j - 1, pdo[message_name(TPDO1, j)])
            for j in NODE_IDS}
    rpdo = {pdo[message_name(RPDO1, j)].frame_id: (j - 1, pdo[message_name(RPDO1, j)])
            for j in NODE_IDS}
    i_word, i_pos = pdo[message_name(TPDO1, 1)].indices("J1_Statusword", "J1_PositionActual")
    i_cw, i_tq = pdo[message_name(RPDO1, 1)].indices("J1_Controlword", "J1_TargetTorque")
    rad = 2.0 * np.pi / scaling.counts_per_rev
    feedback: list[tuple[float, ...]] = []
    torque: list[tuple[float, ...]] = []
    rejected: dict[str, int] = {}
    values = [0.0] * 3
    sync_counter = 0
    got = [False, False]
    pos, enabled = [0, 0], [False, False]
    lagging, faulted = [False, False], [False, False]  # the statuswords' bits (the Sample's)
    cmd_got = [False, False]
    cw, target = [0, 0], [0, 0]
    last_row, last_t, sent = -1, float("nan"), 0
    frames = 0
    for msg in messages_in_stamp_order(log):
        frames += 1
        fid = msg.arbitration_id
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            continue
        if fid == SYNC_ID:
            sync_counter = msg.data[0] if len(msg.data) == 1 else 0
            got = [False, False]
            cmd_got = [False, False]
        elif fid in tpdo:
            j, codec = tpdo[fid]
            if not _decoded(codec, msg.data, values, rejected):
                continue
            pos[j] = int(values[i_pos])
            word = int(values[i_word])
            enabled[j] = state_of(word) == DriveState.OPERATION_ENABLED
            lagging[j] = bool(word & cia402.SW_EMULATOR_LAGGING)
            faulted[j] = state_of(word) in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE)
            got[j] = True
            if got[0] and got[1]:
                got = [False, False]
                last_row, last_t = len(feedback), msg.timestamp
                feedback.append((msg.timestamp, (sync_counter - 1) % SYNC_OVERFLOW, pos[0],
                                 pos[1], pos[0] * rad, pos[1] * rad,
                                 0.0 if enabled[0] and enabled[1] else 1.0,
                                 float(lagging[0] or lagging[1]),
                                 float(faulted[0] or faulted[1])))
        elif fid in rpdo:
            j, codec = rpdo[fid]
            if not _decoded(codec, msg.data, values, rejected):
                continue
            cw[j], target[j] = int(values[i_cw]), int(values[i_tq])
            cmd_got[j] = True
            if cmd_got[0] and cmd_got[1]:
                cmd_got = [False, False]
                echo = feedback[last_row][1] if last_row >= 0 else -1
                on = cw[0] == cia402.CW_ENABLE_OPERATION == cw[1]
                torque.append((msg.timestamp, sent, echo,
                               cia402.permille_to_torque(target[0], scaling.rated_mnm[0]),
                               cia402.permille_to_torque(target[1], scaling.rated_mnm[1]),
                               1.0 if on else 0.0, (msg.timestamp - last_t) * 1e6,
                               last_row))
                sent += 1
    return feedback, torque, rejected, frames, scaling
