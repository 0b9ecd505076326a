"""The secured classic profile as its unit tests meet it: its DBC, a fixed key and a sender's
start time (the torque and the feedback tests alike)."""

from __future__ import annotations

from uwarm_common.codec import load_codec

CLASSIC_SECOC_DBC = "dbc/uwarm_classic_secoc.dbc"
CODEC = load_codec(CLASSIC_SECOC_DBC)
KEY = bytes(range(16))
START_MS = 1_700_000_000_000  # a sender's clock in ms when it starts
