"""Secured classic, two real processes on the isolated bus: forged encoder samples."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from .host_gate import needs_realtime, on_a_realtime_host, scenario_result

PY = sys.executable
pytestmark = pytest.mark.netns


def test_forged_feedback_never_reaches_a_live_secured_classic_controller(isolated,
                                                                          tmp_path) -> None:
    """A spoofer without the key sends, every millisecond for 1 s, a forged ENCODER_FEEDBACK
    that continues the stream (valid epoch-bound CRC) with an ENCODER_AUTH made with another
    key, and a replayed genuine pair: the controller steps on none of them."""
    on_a_realtime_host(lambda _: _feedback_spoof(isolated), tmp_path)


def _feedback_spoof(isolated) -> None:
    r = isolated([PY, str(Path(__file__).with_name("scenario_feedback_spoof.py"))],
                 timeout=300)
    scenario_result(r)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    c, sent = out["controller"], out["sent"]
    print(f"\nfeedback spoof: sent {sent}, controller {c}, fault {out['controller_fault']}, "
          f"states {out['states_while_spoofing']}, trace q1 {out['trace_q1_range']}")
    assert sent["forged_pairs"] == sent["replayed_pairs"] == 1000
    # spoofed while the loop ran (a pair the host stopped first was spoofed while stopped)
    needs_realtime("ACTIVE" in out["states_while_spoofing"],
                   f"states {out['states_while_spoofing']}")
    # 0 forged samples used: none in the trace, and every sample used came with a verified
    # authenticator of the plant's (never more than the plant sent)
    assert out["samples_at_forged_angle"] == 0
    needs_realtime(out["trace_cycles"] > 200, f"{out['trace_cycles']} law steps")
    assert c["encoder_accepted"] == c["encoder_auth_accepted"] <= out["plant_auth_sent"]
    # every spoofed frame is counted refused: each forged or replayed feedback frame under
    # UNAUTHENTICATED (or its stream verdict), each authenticator under BAD_MAC (or its pair's)
    spoofed = 2 * (sent["forged_pairs"] + sent["replayed_pairs"])
    assert out["ctrl_rejected_during"] >= spoofed
    assert sum(c["rejected"].values()) >= spoofed
    assert c["encoder_auth_rejected"] >= sent["forged_pairs"] + sent["replayed_pairs"]
    # forged frames that arrive as the stream's next value (valid CRC, fresh) reach the MAC
    # check and fail it (385..1042 BAD_MAC in 8 runs, replayed authenticators included);
    # the rest arrive already overtaken by the genuine frame (STALE, REPLAYED, or BAD_CRC
    # across an epoch boundary)
    # across an epoch boundary).  How many arrive in time is the race between the forger's
    # clock and the stream's (385-1,042 in 8 runs of session 5; 5-31 of 1,000 in session 6,
    # also with the host quiet): at least one exercised the MAC check, and none passed it.
    # Reaching it is that race, so a timing check: CI saw 0 BAD_MAC once (3,852 BAD_CRC, the
    # pair in PLANT_FAULT during the spoof: the forger's frames all overtaken or off-epoch),
    # the safety assertions above holding
    needs_realtime(c["rejected"]["BAD_MAC"] >= 1,
                   f"no forged frame reached the MAC check (rejected {c['rejected']}, fault "
                   f"{out['controller_fault']})")
