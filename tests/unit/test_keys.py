"""`uwarm-hil keygen FILE`: a key every node and tool reads, in a new file of mode 600."""

from __future__ import annotations

import stat
import subprocess
import sys

from uwarm_common.secoc import load_key

KEYGEN = [sys.executable, "-m", "uwarm_hil.cli", "keygen"]


def test_keygen_writes_a_new_private_key_the_nodes_load(tmp_path) -> None:
    paths = [tmp_path / "a.key", tmp_path / "b.key"]
    for path in paths:
        r = subprocess.run([*KEYGEN, str(path)], capture_output=True, text=True, timeout=60,
                           env={"PATH": "/usr/bin:/bin"})
        assert r.returncode == 0, r.stderr
        assert f"--key-file {path}" in r.stderr and f"UWARM_KEY_FILE={path}" in r.stderr
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
    keys = [load_key(p) for p in paths]
    assert all(len(k) == 16 for k in keys) and keys[0] != keys[1]


def test_keygen_never_overwrites_a_file(tmp_path) -> None:
    path = tmp_path / "operator.key"
    path.write_text("someone's notes\n")
    r = subprocess.run([*KEYGEN, str(path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "never overwritten" in r.stderr
    assert path.read_text() == "someone's notes\n"


def test_the_nodes_take_the_key_file_flag_into_their_config(tmp_path) -> None:
    from controller.cli import build_parser as controller_parser
    from controller.cli import configure as configure_controller
    from plant_emulator.cli import build_parser as plant_parser
    from plant_emulator.cli import configure as configure_plant

    toml = tmp_path / "node.toml"
    toml.write_text("key_file = 'from-config.key'\n")
    for parser, configure in ((controller_parser, configure_controller),
                              (plant_parser, configure_plant)):
        args = parser().parse_args(["--config", str(toml), "--key-file", "from-flag.key"])
        assert configure(args).key_file == "from-flag.key"  # the flag over the config
        args = parser().parse_args(["--config", str(toml)])
        assert configure(args).key_file == "from-config.key"


def test_keygen_names_the_key_by_its_absolute_path(tmp_path) -> None:
    r = subprocess.run([*KEYGEN, "relative.key"], capture_output=True, text=True, timeout=60,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert f"UWARM_KEY_FILE={tmp_path / 'relative.key'}" in r.stderr


def test_keygen_names_both_uses_of_a_key(tmp_path) -> None:
    """Issue 26: `keygen frames.key` (the README's secured-frames key) said to give it with
    --key-file, the operator's flag, and named neither --frame-key-file nor its variable."""
    r = subprocess.run([*KEYGEN, "frames.key"], capture_output=True, text=True, timeout=60,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    where = tmp_path / "frames.key"
    assert f"--frame-key-file {where} or UWARM_FD_KEY_FILE={where}" in r.stderr
    assert f"--key-file {where}" in r.stderr and len(r.stderr.strip().splitlines()) == 1
