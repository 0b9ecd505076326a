"""Every bad input, through the console scripts: exit 2, one line naming the problem and what
was expected, no traceback, and nothing started (no bus opened, no namespace entered)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.cli_forks import CliForks
from tests.unprivileged import AS_NOBODY, skip_unless_nobody_can_run_the_cli
from uwarm_hil.cli import COMMANDS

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
    # the fuzzed inputs of issue 27 (each once ended in a traceback, was taken silently, or
    # was refused by a node only after `uwarm-hil run` had opened the bus)
    (tmp / "phase_inf.toml").write_text("phase_target_us = inf\n")
    (tmp / "cpu_huge.toml").write_text("[realtime]\ncpu = 1000000000000000000\n")
    (tmp / "cpu_float.toml").write_text("[realtime]\ncpu = 1e18\n")
    (tmp / "delay_inf.toml").write_text("[faults.bus]\ndelay_ms = inf\n")
    (tmp / "state_nan.toml").write_text("[plant]\ninitial_state = [nan, 0.0, 0.0, 0.0]\n")
    (tmp / "speed_inf.toml").write_text("[plant.current]\nspeed = inf\n")
    (tmp / "deep.toml").write_text("x = " + "[" * 3000 + "]" * 3000 + "\n")
    (tmp / "no_key.toml").write_text("key_file = '/nonexistent/uwarm.key'\n")
    dbc = (ROOT / "dbc" / "uwarm.dbc").read_text()
    torque = "SG_ TorqueCmd_Joint1 : 16|16@1- (0.002,0) [-60|60]"
    for name, new in (("narrow", torque.replace("[-60|60]", "[-40|40]")),
                      ("offgrid", torque.replace("[-60|60]", "[-60.001|60]")),
                      ("negscale", torque.replace("(0.002,0)", "(-0.002,0)"))):
        (tmp / f"{name}.dbc").write_text(dbc.replace(torque, new))
    (tmp / "narrow_dbc.toml").write_text(f"dbc = '{tmp / 'narrow.dbc'}'\n")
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
            "readme": str(ROOT / "README.md"), "campaign": str(ROOT / "campaign.example.toml"),
            **{n: str(tmp / f"{n}.toml") for n in ("phase_inf", "cpu_huge", "cpu_float",
                                                  "delay_inf", "state_nan", "speed_inf", "deep",
                                                  "no_key")},
            **{n: str(tmp / f"{n}.dbc") for n in ("narrow", "offgrid", "negscale")},
            "narrow_toml": str(tmp / "narrow_dbc.toml")}


# pyserial present (pyxcp, a dev dependency, brings it): the port's own error; absent: the hint
SERIAL_ANSWER = "pip install 'python-can[serial]'" if importlib.util.find_spec("serial") is None \
    else "could not open port /dev/ttyUSB9"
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
    (CTRL + ["--boot-timeout", "0"], "--boot-timeout: 0: expected a finite number in (0, 3600] s"),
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
    (PLANT + ["-i", "serial", "-c", "/dev/ttyUSB9"], SERIAL_ANSWER),
    (["HOME={home}"] + CTRL, "cannot read the python-can configuration"),
    (["HOME={home}"] + HIL + ["operator", "enable"], "MissingSectionHeaderError"),
    (HIL + ["replay", "{readme}"], "not a readable CAN log"),
    (HIL + ["busload", "--dbc", "{dir}/none.dbc"], "DBC file not found"),
    (CTRL + ["--dbc", "{readme}", "-i", "virtual"], "cannot load DBC"),
    (HIL + ["run", "--controller-config", "{dbc_toml}"], "DBC file not found"),
    (HIL + ["replay", "{dir}/none.log"], "no such log file"),
    (HIL + ["report", "{dir}"], "not a run folder (no summary.json of `uwarm-hil run`) nor a "
                                "paper folder"),
    (CTRL + ["--config", "{dir}", "-i", "virtual"], "is a directory; expected a TOML file"),
    (PLANT + ["--config", "{latin1}", "-i", "virtual"], "not UTF-8 text"),
    (HIL + ["run", "--plant-config", "{latin1}"], "not UTF-8 text"),
    (HIL + ["run", "--out", "{under_file}"], "not writable"),
    (CTRL + ["-i", "virtual", "--run-dir", "{under_file}"], "not writable"),
    (HIL + ["run", "--log-max-bytes", "10"], "--log-max-bytes: 10: expected an integer"),
    (HIL + ["run", "--lockstep-timeout", "0"], "--lockstep-timeout: 0: expected a finite number "
                                               "in (0, 3600] s"),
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
    # issue 27's fuzzed inputs: through the node, and through `uwarm-hil run`'s pre-check
    (CTRL + ["--config", "{phase_inf}", "-i", "virtual"], "phase_target_us = inf; expected a "
                                                          "finite number"),
    (HIL + ["run", "--controller-config", "{phase_inf}"], "phase_target_us = inf; expected"),
    (CTRL + ["--config", "{cpu_huge}", "-i", "virtual"], "[realtime] cpu = 1e+18: expected "
                                                         "-1..1023"),
    (HIL + ["run", "--controller-config", "{cpu_float}"], "realtime.cpu = 1e+18; expected an "
                                                          "integer"),
    (PLANT + ["--config", "{delay_inf}", "-i", "virtual"], "faults.bus.delay_ms = inf; expected "
                                                           "a finite number"),
    (PLANT + ["--config", "{state_nan}", "-i", "virtual"], "plant.initial_state[0] = nan; "
                                                           "expected a finite number"),
    (HIL + ["run", "--plant-config", "{speed_inf}"], "plant.current.speed = inf; expected"),
    (CTRL + ["--config", "{deep}", "-i", "virtual"], "nested too deeply for a config"),
    (HIL + ["run", "--plant-config", "{deep}"], "nested too deeply for a config"),
    (HIL + ["campaign", "{deep}"], "nested too deeply for a config"),
    (HIL + ["run", "--controller-config", "{no_key}"], "/nonexistent/uwarm.key"),
    (HIL + ["run", "--plant-config", "{no_key}"], "/nonexistent/uwarm.key"),
    # issue 26: what a newcomer meets (each once a traceback, or taken silently)
    (HIL + ["paper", "--duration", "0"], "--duration: 0: expected a finite number in [0.01, "
                                         "3600] s"),
    (HIL + ["paper", "--duration", "-1"], "--duration: -1: expected a finite number in [0.01"),
    (HIL + ["pareto", "--duration", "0"], "--duration: 0: expected a finite number in [0.01"),
    (HIL + ["pareto", "--scales", "1", "0"], "--scales: 0: expected a finite number in (0, "),
    (HIL + ["compare", "--duration", "0"], "--duration: 0: expected a finite number in [0.01"),
    (HIL + ["campaign", "{campaign}", "--workers", "0"], "--workers: 0: expected an integer in "
                                                         "[1, 4096]"),
    (HIL + ["paper", "--out", "{under_file}"], "--out {under_file}: not writable"),
    (HIL + ["pareto", "--out", "{under_file}"], "--out {under_file}: not writable"),
    (HIL + ["compare", "--out", "{under_file}"], "--out {under_file}: not writable"),
    (HIL + ["campaign", "{campaign}", "--out", "{under_file}"], "--out {under_file}: not "
                                                                "writable"),
    (HIL + ["replay", "{readme}", "--out", "{under_file}"], "--out {under_file}: not writable"),
    (HIL + ["campaign", "{campaign}", "--out", "{dir}/c", "--scheduler", "tcp://127.0.0.1:9"],
     "--scheduler tcp://127.0.0.1:9: cannot connect ([Errno 111] Connection refused); expected "
     "a running Dask scheduler"),
    (["HOME={dir}"] + HIL + ["operator", "estop"], "no CAN interface named: pass -i/--interface "
                                                   "and -c/--channel"),
    (["HOME={dir}"] + CTRL, "no CAN interface named: pass -i/--interface"),
    (["HOME={dir}"] + PLANT, "no CAN interface named: pass -i/--interface"),
    # the operator key: one flag, config key and variable on every node and tool
    (HIL + ["keygen", "{key}"], "{key}: exists; a key file is never overwritten"),
    (HIL + ["keygen", "{under_file}"], "cannot create it (Not a directory)"),
    (CTRL + ["--key-file", "{dir}/none.key", "-i", "virtual"],
     "key file {dir}/none.key: No such file or directory"),
    (PLANT + ["--key-file", "{key644}", "-i", "virtual"], "is accessible by group/others"),
    (["UWARM_KEY_FILE={dir}/none.key"] + CTRL + ["-i", "virtual"],
     "key file {dir}/none.key: No such file or directory"),
    (HIL + ["run", "--key-file", "{dir}/none.key"], "key file {dir}/none.key: No such file"),
    (HIL + ["run", "--key-file", "{key644}"], "is accessible by group/others (mode 0644)"),
    (["UWARM_KEY_FILE={dir}/none.key"] + HIL + ["run"], "key file {dir}/none.key: No such"),
    (CTRL + ["--dbc", "{narrow}", "-i", "virtual"], "TorqueCmd_Joint1: the actuator limit "
                                                    "+-tau_max[0] [-50.0|50.0] exceeds the DBC "
                                                    "range [-40.0|40.0]"),
    (HIL + ["run", "--controller-config", "{narrow_toml}"], "exceeds the DBC range [-40.0|40.0]"),
    (CTRL + ["--dbc", "{offgrid}", "-i", "virtual"], "TorqueCmd_Joint1: range end -60.001 is "
                                                     "not on the scale grid"),
    (PLANT + ["--dbc", "{negscale}", "-i", "virtual"], "TorqueCmd_Joint1: negative scale -0.002 "
                                                       "flips the sign on the wire"),
    # the browser console and the export
    (HIL + ["monitor", "-i", "virtual", "--port", "70000"], "--port: 70000: expected an integer"),
    (HIL + ["monitor", "-i", "virtual", "--key-file", "{key644}"],
     "is accessible by group/others"),
    (HIL + ["monitor", "-i", "socketcan", "-c", "vcan0"], "no SocketCAN"),
    (HIL + ["run", "--live-port", "-1"], "--live-port: -1: expected an integer"),
    (HIL + ["monitor", "--speed", "2"], "--speed and --step go with --replay BUS_LOG"),
    (HIL + ["monitor", "--replay", "{dir}/none.log"],
     "--replay {dir}/none.log: No such file or directory"),
    (HIL + ["monitor", "--replay", "{dir}/none.log", "--speed", "0"],
     "--speed: 0: expected a finite number in [0.01, 1000]"),
    (HIL + ["monitor", "--replay", "{dir}/a_file"], "No read support for unknown log format"),
    (HIL + ["export", "{dir}"], "{dir}: no bus.log; expected a run folder"),
    (HIL + ["export", "{dir}", "--format", "xls"], "invalid choice: 'xls'"),
]


def run_case(argv: list[str], files: dict[str, str], forks: CliForks | None = None
             ) -> subprocess.CompletedProcess[str]:
    """``argv`` ([VAR=value...] python -m MODULE ARGS) in the inputs' folder, CAN_* unset;
    through ``forks`` (the same process, started cheaper) when given."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    argv = [a.format(**files) for a in argv]
    while argv and "=" in argv[0] and not argv[0].startswith("/"):
        key, value = argv.pop(0).split("=", 1)
        env[key] = value
    if forks is not None:
        return forks.run(argv[1:], env=env, cwd=files["dir"], timeout=60)
    return subprocess.run(argv, capture_output=True, text=True, timeout=60, env=env,
                          cwd=files["dir"])


@pytest.fixture(scope="module")
def forks() -> Iterator[CliForks]:
    """One interpreter that imported the CLIs; each case is a process forked from it."""
    server = CliForks()
    yield server
    server.close()


def test_a_forked_cli_answers_as_a_fresh_interpreter(tmp_path, forks) -> None:
    """The fork server is only a cheaper start: the same exit status and output as
    ``python -m`` for bad inputs, a help text, an environment variable, a SystemExit with a
    message, and (but for the frames above the module's) an uncaught exception."""
    files = _files(tmp_path)
    for argv in (CASES[0][0], CASES[-1][0], HIL + ["busload", "--help"],
                 ["HOME={home}"] + CTRL, [PY, "-m", "json.tool", "{readme}"]):
        fresh, forked = run_case(argv, files), run_case(argv, files, forks)
        assert (forked.returncode, forked.stdout, forked.stderr) == \
            (fresh.returncode, fresh.stdout, fresh.stderr), argv
    argv = [PY, "-m", "zipfile", "-l", "{dir}/none.zip"]
    fresh, forked = run_case(argv, files), run_case(argv, files, forks)
    assert forked.returncode == fresh.returncode == 1
    assert forked.stderr.startswith("Traceback") and fresh.stderr.startswith("Traceback")
    assert forked.stderr.splitlines()[-1] == fresh.stderr.splitlines()[-1]


@pytest.mark.parametrize("argv, expected", CASES, ids=[" ".join(c[0][2:]) if "=" not in c[0][0] else
                                             " ".join([c[0][0], *c[0][3:]]) for c in CASES])
def test_bad_input_is_one_line_and_exit_2(tmp_path, forks, argv, expected) -> None:
    files = _files(tmp_path)
    r = run_case(argv, files, forks)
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
    *(["uwarm-hil", c] for c in COMMANDS),  # every command `uwarm-hil --help` lists
])
def test_every_command_answers_version(argv) -> None:
    from importlib.metadata import version

    exe = str(Path(sys.executable).parent / argv[0])
    r = subprocess.run([exe, *argv[1:], "--version"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and r.stdout.strip().endswith(version("uwarm-hil")), r.stderr


# ------------------------------------------------------------------ the generated sweep
def _numeric_keys(cls: type, prefix: str = "") -> list[tuple[str, type, str]]:
    """(dotted TOML key, the dataclass that holds it, field name) for every numeric key."""
    import dataclasses
    import typing

    from uwarm_common.config import numeric_fields

    hints = typing.get_type_hints(cls)
    out = [(f"{prefix}{name}", cls, name) for name in numeric_fields(cls)]
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            out += _numeric_keys(hints[f.name], f"{prefix}{f.name}.")
    return out


def _roots():
    from controller.config import ControllerConfig
    from plant_emulator.node import PlantNodeConfig

    return {"controller": ControllerConfig, "plant": PlantNodeConfig}


def _sweep_cases() -> list[tuple[str, str, str, str]]:
    """(root, dotted key, label, TOML value text): for every numeric key, each value no
    config means: inf, -inf, nan, a huge number, a huge integer, a negative number where
    the range has none, a wrong type."""
    import dataclasses
    import typing

    cases = []
    for root, cls in _roots().items():
        for dotted, holder, name in _numeric_keys(cls):
            allowed = holder.BOUNDS[name]
            hint = typing.get_type_hints(holder)[name]
            default = getattr(holder(), name) if all(
                f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
                for f in dataclasses.fields(holder)) else None
            values = [("inf", "inf"), ("-inf", "-inf"), ("nan", "nan"), ("huge", "1e308"),
                      ("huge_int", str(10**20)), ("string", '"x"'), ("table", "{a = 1}")]
            if allowed.low >= 0:
                values.append(("negative", "-1"))
            for label, text in values:
                if typing.get_origin(hint) is tuple:  # the first element bad, the rest kept
                    rest = ", ".join(repr(float(v)) for v in default[1:])
                    text = f"[{text}, {rest}]"
                cases.append((root, dotted, label, text))
    return cases


SWEEP = _sweep_cases()


def test_every_numeric_key_of_every_config_has_a_range() -> None:
    for cls in _roots().values():
        for dotted, holder, name in _numeric_keys(cls):
            assert name in getattr(holder, "BOUNDS", {}), f"{dotted}: no Range in " \
                                                          f"{holder.__name__}.BOUNDS"
    assert len(SWEEP) > 400  # every key, each value (a guard against an empty walk)


@pytest.mark.parametrize("root, key, label, text", SWEEP,
                         ids=[f"{r}:{k}={lab}" for r, k, lab, _ in SWEEP])
def test_sweep_every_numeric_key_refuses_what_no_config_means(tmp_path, root, key, label,
                                                              text) -> None:
    from uwarm_common.config import ConfigError, build, load_toml

    path = tmp_path / "in.toml"
    path.write_text(f"{key} = {text}\n")
    with pytest.raises(ConfigError) as info:
        build(_roots()[root], load_toml(path), source=str(path))
    message = str(info.value)
    assert "\n" not in message and str(path) in message
    assert key.rsplit(".", 1)[-1] in message, message  # it names the key


@pytest.mark.parametrize("root", ["controller", "plant"])
def test_sweep_through_the_launchers_precheck_refuses_before_any_bus(tmp_path, root) -> None:
    """`uwarm-hil run`'s pre-check (the nodes' own validation, no bus): every numeric key
    set to inf is refused with one line naming the key."""
    from uwarm_hil.launch.precheck import check_nodes

    class Refused(Exception):
        pass

    keys = sorted({k for r, k, _, _ in SWEEP if r == root})
    for key in keys:
        text = next(t for r, k, lab, t in SWEEP if (r, k, lab) == (root, key, "inf"))
        path = tmp_path / f"{key}.toml"
        path.write_text(f"{key} = {text}\n")
        flag = ["--config", str(path)]
        with pytest.raises(Refused) as info:
            check_nodes(flag if root == "controller" else [],
                        flag if root == "plant" else [], Refused)
        assert "\n" not in str(info.value) and key.rsplit(".", 1)[-1] in str(info.value)


def _campaign_keys() -> list[tuple[str, str]]:
    from uwarm_hil.experiments.campaigns.spec import PARAMETERS, TOP_BOUNDS

    keys = [("campaign", k) for k in TOP_BOUNDS]
    keys += [(section, k) for section, params in PARAMETERS.items() for k in params
             if (section, k) != ("law", "law")]
    return keys


@pytest.mark.parametrize("section, key", _campaign_keys())
def test_sweep_every_campaign_key_refuses_what_no_spec_means(tmp_path, section, key) -> None:
    from uwarm_common.config import ConfigError
    from uwarm_hil.experiments.campaigns.spec import load_spec

    values = ["inf", "-inf", "nan", "1e308", str(10**20), '"x"', "-1e9",
              '{dist = "uniform", low = 0.5, high = inf}', '{dist = "normal", mean = nan, '
              'sd = 1.0}', "{choice = [1.0, inf]}"]
    for value in values:
        path = tmp_path / "spec.toml"
        path.write_text(f"[{section}]\n{key} = {value}\n")
        with pytest.raises(ConfigError) as info:
            load_spec(path)
        assert "\n" not in str(info.value) and key in str(info.value), (value, info.value)


BIN = Path(sys.executable).parent


@pytest.mark.parametrize("argv, marker, prog", [
    (HIL + ["paper", "--duration", "1", "--no-plots", "--out", "{dir}/paper"],
     "uwarm_hil.experiments.experiment", "uwarm-hil"),
    ([str(BIN / "uwarm-controller"), "-i", "virtual"], "controller.config", "uwarm-controller"),
    ([str(BIN / "uwarm-plant"), "-i", "virtual"], "plant_emulator.physics.arm", "uwarm-plant"),
], ids=["uwarm-hil paper", "uwarm-controller", "uwarm-plant"])
def test_ctrl_c_during_start_up_is_one_line_and_exit_130(tmp_path, argv, marker, prog) -> None:
    """Ctrl-C while a command still imports its modules (once a traceback).  The import-time
    lines on stderr pace the test: through a one-page pipe the child blocks on its next
    line until this reads it, so the signal lands while the command's imports run."""
    import fcntl
    import signal

    read_end, write_end = os.pipe()
    fcntl.fcntl(write_end, 1031, 4096)  # F_SETPIPE_SZ: one page
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    proc = subprocess.Popen([a.format(dir=tmp_path) for a in argv], stderr=write_end,
                            stdout=subprocess.DEVNULL, env={**env, "PYTHONPROFILEIMPORTTIME": "1"})
    os.close(write_end)
    with os.fdopen(read_end) as stderr:
        for line in stderr:
            if line.rstrip().endswith(f" {marker}"):  # the command's imports, not the guard's
                proc.send_signal(signal.SIGINT)
                break
        rest = stderr.read()
    proc.wait(timeout=120)
    said = [ln for ln in rest.splitlines() if not ln.startswith("import time:")]
    assert proc.returncode == 130, rest[-3000:]
    assert said == [f"{prog}: interrupted"], said
    assert not (tmp_path / "paper" / "table.json").exists()


@pytest.fixture
def read_only(tmp_path: Path):  # type: ignore[no-untyped-def]
    """A folder the commands cannot write, and the prefix and environment that run them
    there: as root (who writes anywhere) they run as nobody; otherwise it is mode 555."""
    import shutil
    import tempfile

    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    if os.geteuid() != 0:
        folder = tmp_path / "read-only"
        folder.mkdir()
        (folder / "summary.json").write_text('{"ok": true, "problems": []}')
        folder.chmod(0o555)
        yield folder, [], env
        folder.chmod(0o755)
        return
    skip_unless_nobody_can_run_the_cli()  # root: the commands run as nobody
    base = Path(tempfile.mkdtemp(prefix="uwarm-ro-"))  # /tmp: reachable for nobody
    base.chmod(0o755)
    home = base / "home"  # numba's cache, matplotlib's config: somewhere nobody can write
    home.mkdir()
    home.chmod(0o777)
    folder = base / "read-only"
    folder.mkdir()
    (folder / "summary.json").write_text('{"ok": true, "problems": []}')
    folder.chmod(0o555)
    env["HOME"] = str(home)
    yield folder, AS_NOBODY, env
    shutil.rmtree(base)


@pytest.mark.parametrize("command", [
    ["paper", "--out", "{ro}"], ["pareto", "--out", "{ro}"], ["compare", "--out", "{ro}"],
    ["campaign", str(ROOT / "campaign.example.toml"), "--out", "{ro}"],
    ["replay", str(ROOT / "README.md"), "--out", "{ro}"], ["report", "{ro}"]],
    ids=lambda c: c[0])
def test_a_read_only_output_folder_is_refused_before_any_work(read_only, command) -> None:
    folder, prefix, env = read_only
    argv = [*prefix, *HIL, *(a.format(ro=folder) for a in command)]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=120, env=env,
                       cwd=folder.parent)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"{folder}: not writable" in r.stderr and "running" not in r.stderr
    assert sorted(p.name for p in folder.iterdir()) == ["summary.json"]
