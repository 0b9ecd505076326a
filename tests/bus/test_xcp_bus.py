"""XCP across processes on the isolated bus (lockstep: no real time needed): pyxcp in one
process, the controller with ``--xcp`` and the plant in two others (scenario_xcp.py)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from tests.bus.scenario_xcp import angle_samples
from uwarm_common.codec import load_codec

PY = sys.executable
pytestmark = pytest.mark.netns
HERE = Path(__file__).parent
pytest.importorskip("pyxcp")


def _feedback_angles(bus_log: Path) -> list[tuple[float, float]]:
    """Every ENCODER_FEEDBACK frame of the recording, as float32 angles (rad)."""
    codec = load_codec()
    fb = codec.database.get_message_by_name("ENCODER_FEEDBACK")
    per_count = 2.0 * math.pi / codec.encoder_counts_per_rev("ENCODER_FEEDBACK",
                                                              "Encoder_Joint1")
    out = []
    for msg in can.LogReader(str(bus_log)):
        if msg.arbitration_id == fb.frame_id:
            v = fb.decode(msg.data, scaling=False, decode_choices=False)
            out.append((float(np.float32(v["Encoder_Joint1"] * per_count)),
                        float(np.float32(v["Encoder_Joint2"] * per_count))))
    return out


def test_pyxcp_calibrates_and_measures_the_controller_across_processes(isolated,
                                                                       tmp_path) -> None:
    out = tmp_path / "run"
    r = isolated([PY, str(HERE / "scenario_xcp.py"), str(out)], timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["ready"], res["controller_stderr"]
    assert res["name"] == "uwarm" and res["a2l_is_the_generated_one"]
    assert res["locked_before"] and not res["locked_after"]
    assert res["write_locked"] == "NotImplementedError: Pre-action UNLOCK_SLAVE"  # 0x25's
    start = res["n1_before"]
    assert res["n1_after"] == [11.0, 3.0] == res["n1_after_refusal"]
    assert res["out_of_range"] == 0x22  # ERR_OUT_OF_RANGE
    changes = [line.split(",") for line in res["changes"][1:]]
    assert [(c[2], float(c[3]), float(c[4]), c[5]) for c in changes] == [
        ("N1[0]", start[0], 11.0, "READY"), ("N1[1]", start[1], 3.0, "READY")]
    assert res["active"] and res["lambda_in_active"] == 0x23  # ERR_WRITE_PROTECTED
    summary = json.loads((out / "controller_summary.json").read_text())
    assert summary["xcp"]["parameter_changes"] == 2
    assert summary["config"]["law"]["n1"] == start  # the start-up config, as configured
    # DAQ: the 1 kHz list gives every cycle; its angles are the feedback frames' on the bus
    assert res["budget_refusal"] == 0x2A and res["daq_eight"] == 0
    fast = angle_samples([bytes.fromhex(f) for f in res["daq_1ms"]], res["first_pid_1ms"])
    slow = angle_samples([bytes.fromhex(f) for f in res["daq_10ms"]], res["first_pid_10ms"])
    assert len(fast) >= 500 and len(slow) >= 30
    cycles = sorted(fast)
    assert cycles == list(range(cycles[0], cycles[0] + len(cycles)))
    assert all(b - a == 10 for a, b in zip(sorted(slow), sorted(slow)[1:], strict=False))
    feedback = _feedback_angles(out / "bus.log")
    moving = [c for c in cycles if fast[c] != (0.0, 0.0)]
    assert len(moving) >= 400  # ACTIVE: the estimate follows the arm
    # each sample is a feedback frame of the bus, in the order the bus carried them (a frame
    # the controller did not step on, e.g. one it rejected, is skipped, never reordered)
    at, unmatched = 0, []
    for c in moving:
        try:
            at = feedback.index(fast[c], at)
        except ValueError:
            unmatched.append(c)
    assert not unmatched, f"{len(unmatched)} of {len(moving)} samples not on the bus in order"
