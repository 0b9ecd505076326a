"""replay --rerun judges a feedback frame with the plant's lagging bit as the node does.

A real-time run's frame that arrives 10 periods late spans 10 periods (the arrival grid
says so), unless the plant's lagging bit says it stalled and did not simulate them: then
it spans the counter's one step, exactly as a frame on time would.
"""

from __future__ import annotations

import numpy as np

from controller.config import ControllerConfig
from uwarm_hil.replay.log import FEEDBACK_COLUMNS, TORQUE_COLUMNS, Replay, rerun

LATE = 12  # the frame that arrives late


def _replay(late_by_periods: int, lagging: bool) -> Replay:
    feedback, torque = [], []
    t = 0.0
    for k in range(30):
        t += 1e-3 * (late_by_periods if k == LATE else 1)
        counts = 40 * k  # the arm moving at a steady pace, one counter step per frame
        row = dict.fromkeys(FEEDBACK_COLUMNS, 0.0)
        row.update(t=t, counter=k, counts1=counts, counts2=-counts,
                   lagging=float(lagging and k == LATE))
        feedback.append([row[c] for c in FEEDBACK_COLUMNS])
        tq = dict.fromkeys(TORQUE_COLUMNS, 0.0)
        tq.update(t=t + 2e-4, counter=k, echo=k, enable=1.0, feedback_row=k)
        torque.append([tq[c] for c in TORQUE_COLUMNS])
    return Replay(np.array(feedback), np.array(torque), {}, 60, 4096, 256)


def test_a_lagging_late_frame_spans_one_period_as_the_node_counts_it() -> None:
    cfg = ControllerConfig()
    assert not cfg.lockstep  # real time: the arrival grid counts
    on_time = rerun(_replay(1, lagging=False), cfg)
    late = rerun(_replay(10, lagging=False), cfg)
    lagging = rerun(_replay(10, lagging=True), cfg)
    assert on_time.shape == late.shape == lagging.shape == (30, 2)
    # the late frame without the bit: 10 periods of reference time and motion, other torques
    assert not np.array_equal(late[LATE:], on_time[LATE:])
    # with the bit: one period, as on time, bit for bit
    np.testing.assert_array_equal(lagging, on_time)
