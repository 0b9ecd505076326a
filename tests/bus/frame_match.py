"""Which torque frames the plant applied that the controller never sent: from the two nodes'
own byte-exact frame logs (controller_torque_tx.csv, plant_torque_rx.csv)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

WORDS = ("w0", "w1", "w2", "w3")


def _frames(csv: Path, applied_only: bool = False) -> Counter[tuple[int, ...]]:
    header = csv.read_text().split("\n", 1)[0].split(",")
    rows = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    if applied_only:
        rows = rows[rows[:, header.index("applied")] == 1]
    words = rows[:, [header.index(w) for w in WORDS]]
    return Counter(tuple(int(v) for v in row) for row in words)


def _not_in(frames: Counter[tuple[int, ...]], sent: Counter[tuple[int, ...]]) -> int:
    """Frames not byte-equal to a sent one (one seen more often than sent counts too)."""
    return sum(max(0, n - sent[k]) for k, n in frames.items())


def unsent_frames_applied(controller_dir: Path, plant_dir: Path | None = None
                          ) -> dict[str, int]:
    """Torque frames the controller sent, the plant accepted, and those the plant accepted
    or applied (not latched at zero torque then) that the controller never sent."""
    plant_dir = plant_dir or controller_dir
    sent = _frames(controller_dir / "controller_torque_tx.csv")
    accepted = _frames(plant_dir / "plant_torque_rx.csv")
    applied = _frames(plant_dir / "plant_torque_rx.csv", applied_only=True)
    return {"sent": sum(sent.values()), "accepted": sum(accepted.values()),
            "applied": sum(applied.values()), "accepted_not_sent": _not_in(accepted, sent),
            "applied_not_sent": _not_in(applied, sent)}
