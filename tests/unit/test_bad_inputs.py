"""Every bad input, through the console scripts: exit 2, one line naming the problem and what
was expected, no traceback, and nothing started (no bus opened, no namespace entered)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

PY = sys.executable
HIL = [PY, "-m", "uwarm_hil.cli"]
CTRL = [PY, "-m", "controller.cli"]
PLANT = [PY, "-m", "plant_emulator.cli"]
ROOT = Path(__file__).resolve().parents[2]


def _files(tmp: Path) -> dict[str, str]:
    """The on-disk inputs the cases refer to as {name}."""
    (tmp / "home").mkdir()
    (tmp / "home" / ".canrc").write_text("[default\ninterface = socketcan\n")
    (tmp / "latin1.toml").write_bytes("rate_hz = 1000.0 # caf\xe9\n".encode("latin-1"))
    (tmp / "a_file").write_text("")
    (tmp / "fb.toml").write_text("feedback_timeout_periods = 1000000000\n")
    (tmp / "wd.toml").write_text("watchdog_ms = 1e300\n")
    (tmp / "rate.toml").write_text("rate_hz = 5.0\n")
    (tmp / "dbc.toml").write_text(f"dbc = '{tmp / 'none.dbc'}'\n")
    for name, mode in (("key", 0o600), ("key644", 0o644)):
        (tmp / name).write_bytes(bytes(range(16)))
        (tmp / name).chmod(mode)
    return {"key": str(tmp / "key"), "key644": str(tmp / "key644"),
            "fd_dbc": str(ROOT / "dbc" / "uwarm_fd_secoc.dbc"),
            "classic_dbc": str(ROOT / "dbc" / "uwarm.dbc"),
            "home": str(tmp / "home"), "latin1": str(tmp / "latin1.toml"),
            "dir": str(tmp), "under_file": str(tmp / "a_file" / "run"),
            "fb": str(tmp / "fb.toml"), "wd": str(tmp / "wd.toml"), "rate": str(tmp / "rate.toml"),
            "dbc_toml": str(tmp / "dbc.toml"),
            "readme": str(ROOT / "README.md")}


# (command, expected words in the one line); {name} is filled from _files
CASES = [
    (HIL + ["run", "--duration", "-1"], "--duration: -1: expected a finite number in (0,"),
    (HIL + ["run", "--duration", "nan"], "--duration: nan: expected a finite number"),
    (HIL + ["run", "--duration", "inf"], "--duration: inf: expected a finite number"),
    (CTRL + ["--rate", "0"], "--rate: 0: expected a finite number in [10, 10000] Hz"),
    (CTRL + ["--rate", "-5"], "--rate: -5: expected"),
    (CTRL + ["--rate", "1e7"], "--rate: 1e7: expected"),
    (CTRL + ["--rate", "nan"], "--rate: nan: expected"),
    (HIL + ["run", "--model-error", "5"], "--model-error: 5: expected a finite number in [-0.9"),
    (HIL + ["run", "--drop-rate", "2"], "--drop-rate: 2: expected a finite number in [0, 1]"),
    (HIL + ["run", "--watchdog-ms", "-1"], "--watchdog-ms: -1: expected a finite number in (0,"),
    (HIL + ["run", "--watchdog-ms", "0"], "--watchdog-ms: 0: expected"),
    (PLANT + ["--watchdog-ms", "inf"], "--watchdog-ms: inf: expected"),
    (PLANT + ["--watchdog-ms", "1e300"], "--watchdog-ms: 1e300: expected"),
    (PLANT + ["--substeps", "0"], "--substeps: 0: expected an integer in [1, 100]"),
    (CTRL + ["--feedback-timeout", "1e9"], "--feedback-timeout: '1e9': expected an integer"),
    (HIL + ["run", "--feedback-timeout", "1000000000"], "expected an integer in [1, 1000]"),
    (CTRL + ["--config", "{fb}", "-i", "virtual"], "feedback_timeout_periods = 1e+09: expected"),
    (PLANT + ["--config", "{wd}", "-i", "virtual"], "watchdog_ms = 1e+300: expected"),
    (HIL + ["run", "--controller-config", "{rate}"], "rate_hz = 5.0: expected 10..10000"),
    (HIL + ["run", "-i", "virtual"], "virtual bus connects threads of one process"),
    (HIL + ["run", "-c", "vcan0"], "-c/--channel without -i/--interface"),
    (HIL + ["operator", "enable", "-i", "socketcan", "-c", "vcan0"], "no SocketCAN"),
    (HIL + ["inject", "random", "-i", "socketcan", "-c", "vcan0"], "no SocketCAN"),
    (HIL + ["bustest", "-i", "socketcan", "-c", "vcan0"], "no SocketCAN"),
    (HIL + ["run", "-i", "socketcan", "-c", "vcan0"], "no SocketCAN"),
    (CTRL + ["-i", "socketcan", "-c", "vcan0"], "no SocketCAN"),
    (HIL + ["operator", "enable", "-i", "nonesuch"], "invalid choice: 'nonesuch'"),
    (["CAN_INTERFACE=nonesuch"] + CTRL, "'nonesuch' is not a python-can interface"),
    (["CAN_INTERFACE=nonesuch"] + HIL + ["bustest"], "'nonesuch' is not a python-can interface"),
    (HIL + ["operator", "enable", "-i", "kvaser"], "interface 'kvaser' needs -c/--channel"),
    (HIL + ["inject", "babble", "-i", "vector"], "interface 'vector' needs -c/--channel"),
    (HIL + ["bustest", "-i", "socketcand"], "interface 'socketcand' needs -c/--channel"),
    (PLANT + ["-i", "serial", "-c", "/dev/ttyUSB9"], "pip install 'python-can[serial]'"),
    (["HOME={home}"] + CTRL, "cannot read the python-can configuration"),
    (["HOME={home}"] + HIL + ["operator", "enable"], "MissingSectionHeaderError"),
    (HIL + ["replay", "{readme}"], "not a readable CAN log"),
    (HIL + ["busload", "--dbc", "{dir}/none.dbc"], "DBC file not found"),
    (CTRL + ["--dbc", "{readme}", "-i", "virtual"], "cannot load DBC"),
    (HIL + ["run", "--controller-config", "{dbc_toml}"], "DBC file not found"),
    (HIL + ["replay", "{dir}/none.log"], "no such log file"),
    (CTRL + ["--config", "{dir}", "-i", "virtual"], "is a directory; expected a TOML file"),
    (PLANT + ["--config", "{latin1}", "-i", "virtual"], "not UTF-8 text"),
    (HIL + ["run", "--plant-config", "{latin1}"], "not UTF-8 text"),
    (HIL + ["run", "--out", "{under_file}"], "not writable"),
    (CTRL + ["-i", "virtual", "--run-dir", "{under_file}"], "not writable"),
    (HIL + ["run", "--log-max-bytes", "10"], "--log-max-bytes: 10: expected an integer"),
    (HIL + ["operator", "enable", "--repeat", "0"], "--repeat: 0: expected an integer"),
    # the secured CAN FD profile: a key it needs, kept private; --fd and the DBC agree
    (CTRL + ["--fd", "-i", "virtual"], "--fd: the secured CAN FD profile needs a key"),
    (HIL + ["run", "--fd"], "--fd: the secured CAN FD profile needs a key"),
    (PLANT + ["--fd", "--fd-key-file", "{key644}", "-i", "virtual"],
     "is accessible by group/others (mode 0644); run: chmod 600"),
    (HIL + ["run", "--fd", "--fd-key-file", "{key644}"], "is accessible by group/others"),
    (CTRL + ["--fd", "--fd-key-file", "{dir}/none.key", "-i", "virtual"],
     "No such file or directory"),
    (CTRL + ["--fd-key-file", "{key}", "-i", "virtual"], "--fd-key-file is the secured CAN FD "
                                                         "profile's key: add --fd"),
    (PLANT + ["--dbc", "{fd_dbc}", "-i", "virtual"], "this DBC is the secured CAN FD profile: "
                                                     "give --fd"),
    (CTRL + ["--fd", "--fd-key-file", "{key}", "--dbc", "{classic_dbc}", "-i", "virtual"],
     "--fd runs the secured CAN FD profile, but this DBC's TORQUE_COMMAND is a classic frame"),
    (HIL + ["run", "--profile", "cia402", "--lockstep", "--drop-rate", "0.01"],
     "drop_rate with --profile cia402 --lockstep: the CiA 402 lockstep needs a bus that"),
]


def run_case(argv: list[str], files: dict[str, str]) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    argv = [a.format(**files) for a in argv]
    while argv and "=" in argv[0] and not argv[0].startswith("/"):
        key, value = argv.pop(0).split("=", 1)
        env[key] = value
    return subprocess.run(argv, capture_output=True, text=True, timeout=60, env=env,
                          cwd=files["dir"])


@pytest.mark.parametrize("argv, expected", CASES, ids=[" ".join(c[0][2:]) if "=" not in c[0][0] else
                                             " ".join([c[0][0], *c[0][3:]]) for c in CASES])
def test_bad_input_is_one_line_and_exit_2(tmp_path, argv, expected) -> None:
    files = _files(tmp_path)
    r = run_case(argv, files)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert len(lines) == 1, r.stderr
    assert expected.format(**files) in lines[0]
    assert not list(Path(files["dir"]).glob("runs")), "a run folder was made"


if __name__ == "__main__":  # prints the table of inputs and answers (for the notes)
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        files = _files(Path(d))
        for argv, _ in CASES:
            r = run_case(argv, files)
            shown = " ".join(a for a in argv if a != PY).replace("-m ", "")
            print(f"| `{shown}` | {r.returncode} | {r.stderr.strip()} |")


@pytest.mark.parametrize("argv", [
    ["uwarm-hil"], ["uwarm-plant"], ["uwarm-controller"],
    *(["uwarm-hil", c] for c in ("run", "paper", "pareto", "report", "replay", "operator",
                                  "busload", "bustest", "inject", "isolated",
                                  "example-config")),
])
def test_every_command_answers_version(argv) -> None:
    from importlib.metadata import version

    exe = str(Path(sys.executable).parent / argv[0])
    r = subprocess.run([exe, *argv[1:], "--version"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and r.stdout.strip().endswith(version("uwarm-hil")), r.stderr
