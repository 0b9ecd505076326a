"""The README's "On vcan0" section, run command for command on vcan0.

The commands are read from the README itself.  The first (set-up) runs to completion; the
others run until stopped, as in a terminal: each is started once the previous one shows on
the bus, then the controller gets Ctrl-C and its last frames must be zero torque with the
drives off, as the README promises.  They run in a scratch folder whose .venv, tools and
dbc point at the repository, so runs/manual lands there.
"""

from __future__ import annotations

import os
import shlex
import subprocess

import pytest

from tests.bus.vcan_support import (
    CANDUMP_TA,
    MARKER_ID,
    REPO,
    WAIT_S,
    BusWatch,
    FrameDecoder,
    Processes,
    drives_off,
    drives_on,
    read_candump,
    torque,
    wait_for_text,
)
from uwarm_common.codec import load_codec

pytestmark = pytest.mark.vcan


def readme_commands() -> list[str]:
    section = (REPO / "README.md").read_text().split("\n## On vcan0\n", 1)[1]
    block = section.split("```sh\n", 1)[1].split("```", 1)[0]
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.strip()]


def test_readme_on_vcan0_section_command_for_command(vcan0, root, can_utils, tmp_path) -> None:
    setup, plant, controller, watch_raw, watch_decoded = readme_commands()
    assert setup.startswith("sudo tools/setup_vcan.sh") and plant.endswith(" &")
    assert "uwarm-controller" in controller and watch_raw.startswith("candump ")
    pipe = [shlex.split(part) for part in watch_decoded.split("|")]
    assert [p[0] for p in pipe] == ["candump", ".venv/bin/cantools"]
    work = tmp_path / "checkout"
    work.mkdir()
    for name in (".venv", "tools", "dbc"):
        (work / name).symlink_to(REPO / name)
    as_root = setup.removeprefix("sudo ") if os.geteuid() == 0 else setup
    r = subprocess.run(shlex.split(as_root), cwd=work, capture_output=True, text=True,
                       timeout=WAIT_S)
    assert r.returncode == 0, r.stdout + r.stderr
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # see cantools' output as it comes
    raw, decoded = tmp_path / "candump.out", tmp_path / "decoded.out"
    with Processes(tmp_path) as procs, BusWatch(vcan0, procs) as bus:
        # the two watchers first: in their own terminals they run beside the nodes anyway,
        # and their start-up (cantools imports matplotlib: a minute under emulation)
        # overlaps the nodes' instead of holding the lockstep pair running flat out
        procs.start("candump", shlex.split(watch_raw), cwd=work, stdout=raw.open("wb"))
        first = subprocess.Popen(pipe[0], cwd=work, stdout=subprocess.PIPE)
        procs.procs["candump -L"] = first
        procs.start("cantools", pipe[1], cwd=work, stdin=first.stdout,
                    stdout=decoded.open("wb"), env=env)
        assert first.stdout is not None
        first.stdout.close()  # cantools holds the pipe now
        procs.start("plant", shlex.split(plant.removesuffix("&")), cwd=work)
        bus.wait_for(lambda name, v: name == "ENCODER_FEEDBACK", "plant feedback")
        procs.start("controller", shlex.split(controller), cwd=work)
        bus.wait_for(drives_on, "torque with drives on (--enable-on-start)")
        wait_for_text(raw, lambda t: " 100 " in t, "torque frames", procs)
        wait_for_text(decoded, lambda t: "\nTORQUE_COMMAND(" in t, "decoded torque", procs)

        assert procs.interrupt("controller") == 0  # Ctrl-C
        bus.mark(0xEE)  # after the controller's last frames: we have read them all now
        wait_for_text(raw, lambda t: " 7FF " in t, "the end marker", procs)
        assert (work / "runs" / "manual" / "controller_summary.json").exists()
        for name in ("plant", "candump", "candump -L"):
            assert procs.interrupt(name) in (0, -2), name  # candump dies of SIGINT or exits 0
        assert procs.procs["cantools"].wait(timeout=WAIT_S) == 0, procs.output("cantools")
        # the test's socket (8 MB) saw the whole bus: the README's promise is checked there
        assert bus.dropped() == 0
        on_bus, torques = list(bus.raw), [f for f in bus.frames if torque(*f)]

    assert any(drives_on(*t) for t in torques)
    assert len(torques) >= 3 and all(drives_off(*t) for t in torques[-3:]), torques[-3:]
    # what candump printed is the bus, stamp for stamp (its default socket buffer may drop
    # frames when it cannot keep up, as under emulation: those are counted, not checked)
    shown = read_candump(raw, CANDUMP_TA)
    stamps: dict[tuple[int, bytes], list[float]] = {}
    for f in on_bus:
        stamps.setdefault((f.frame_id, f.data), []).append(float(f.timestamp))
    # candump truncates the kernel's stamp to microseconds, python-can rounds it
    assert shown and all(any(abs(float(f.timestamp) - t) <= 1.5e-6
                             for t in stamps.get((f.frame_id, f.data), ())) for f in shown)
    lost = sum(f.frame_id != MARKER_ID for f in on_bus) - len(shown)
    print(f"candump -ta showed {len(shown)} of {len(shown) + lost} frames")
    follow = FrameDecoder(load_codec())  # the torque stream is bound: sync on its challenges
    assert any(t and drives_on(*t) for t in (follow(f.frame_id, f.data) for f in shown))
    lines = decoded.read_text().splitlines()
    assert "ENCODER_FEEDBACK(" in lines  # cantools' multi-line format: name, then signals
    assert any(line.strip().rstrip(",") == "TorqueCmd_Enable: 0" for line in lines)
    assert all("Unknown frame id 2047" in line for line in lines if "Unknown" in line)
