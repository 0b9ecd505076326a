"""``python -m MODULE ARGS...``, many times, without paying the interpreter's start each time.

A fresh interpreter spends about 0.5 s of CPU importing numpy, python-can and cantools before
a CLI parses its first flag; the bad-input tests run seventy CLIs that stop at that point.
This server imports the CLIs once, then forks one child per request.  The child is its own
process, as ``python -m`` would be: its environment, working directory and argv are the
request's, its module runs as ``__main__`` (imported afresh), its stdout and stderr are its
own files, and it ends as the interpreter ends a program (the exit status of a SystemExit,
an uncaught exception's traceback and status 1, threads joined, atexit run, streams flushed),
so what a test reads is what ``python -m`` would give.

Protocol: one JSON request per line on stdin ({"module", "args", "env", "cwd"}), one JSON
answer per line on the descriptor that was stdout ({"returncode", "stdout", "stderr"}).
"""

from __future__ import annotations

import atexit
import importlib
import json
import os
import runpy
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any, NoReturn

ROOT = Path(__file__).resolve().parents[1]
CLI_MODULES = ("uwarm_hil.cli", "controller.cli", "plant_emulator.cli")


def _preload() -> None:
    """What the CLIs import, the subcommands' modules included (uwarm-hil imports only the
    one it runs)."""
    for name in CLI_MODULES:
        importlib.import_module(name)
    from uwarm_hil.cli import COMMANDS

    for module, _ in COMMANDS.values():
        importlib.import_module(f"uwarm_hil.{module}")


def _child(request: dict[str, Any], out: str, err: str) -> NoReturn:
    """In the forked child: become ``python -m module args`` and never return."""
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    for fd, path in ((1, out), (2, err)):
        os.dup2(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), fd)
    os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
    sys.stdin = open(0, closefd=False)  # noqa: SIM115 - the child's own, for its lifetime
    sys.stdout = open(1, "w", closefd=False)  # noqa: SIM115
    sys.stderr = open(2, "w", closefd=False)  # noqa: SIM115
    sys.path[0] = request["cwd"]  # as `python -m` run there
    module = request["module"]
    sys.modules.pop(module, None)  # imported afresh as __main__, as `python -m` does
    sys.argv = [module, *request["args"]]  # runpy puts the module's file first
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
        code = 0
    except SystemExit as exc:
        code = _exit_status(exc)
    except BaseException:  # noqa: BLE001 - what the interpreter does with an uncaught one
        sys.excepthook(*sys.exc_info())
        code = 1
    # the interpreter's exit, without tearing down the hundreds of modules the server
    # imported (0.25 s of CPU a child): non-daemon threads joined, atexit, streams flushed
    getattr(threading, "_shutdown")()  # noqa: B009 - private, as Py_Finalize calls it
    getattr(atexit, "_run_exitfuncs")()  # noqa: B009
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except OSError:
            code = 120  # as the interpreter exits when it cannot flush stdout
    os._exit(code)


def _exit_status(exc: SystemExit) -> int:
    """The exit status the interpreter gives an uncaught SystemExit."""
    if exc.code is None:
        return 0
    if isinstance(exc.code, int):
        return exc.code & 0xFF
    print(exc.code, file=sys.stderr)
    return 1


def serve(requests: IO[str], answers: IO[str]) -> None:
    _preload()
    # mkdtemp, not TemporaryDirectory: a child runs the atexit handlers, and that one's
    # would remove the folder its parent is about to read
    tmp = tempfile.mkdtemp(prefix="cli-forks-")
    out, err = os.path.join(tmp, "stdout"), os.path.join(tmp, "stderr")
    for line in requests:
        request = json.loads(line)
        for stream in (answers, sys.stdout, sys.stderr):
            stream.flush()  # nothing buffered for the child to write twice
        pid = os.fork()
        if pid == 0:
            answers.close()
            signal.alarm(int(request["timeout"]))  # a hung CLI is killed
            _child(request, out, err)
        _, status = os.waitpid(pid, 0)
        answer = {"returncode": os.waitstatus_to_exitcode(status),
                  "stdout": Path(out).read_text(errors="replace"),
                  "stderr": Path(err).read_text(errors="replace")}
        answers.write(json.dumps(answer) + "\n")
        answers.flush()
    shutil.rmtree(tmp, ignore_errors=True)


class CliForks:
    """The test side: ``run(["-m", module, *args], env=..., cwd=...)`` answers as
    ``subprocess.run([sys.executable, "-m", module, *args], ...)`` would; a CLI still
    running after ``timeout`` seconds is killed (SIGALRM: exit status -14)."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "tests.cli_forks"], cwd=ROOT,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def run(self, argv: Sequence[str], env: Mapping[str, str], cwd: str, timeout: float = 60
            ) -> subprocess.CompletedProcess[str]:
        if argv[:1] != ["-m"] or len(argv) < 2:
            raise ValueError(f"expected ['-m', MODULE, ...], got {argv!r}")
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps({"module": argv[1], "args": list(argv[2:]),
                                          "env": dict(env), "cwd": cwd,
                                          "timeout": timeout}) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the CLI fork server ended (exit {self.proc.wait()})")
        a = json.loads(line)
        return subprocess.CompletedProcess([sys.executable, *argv], a["returncode"],
                                           a["stdout"], a["stderr"])

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


def main() -> None:
    answers = os.fdopen(os.dup(1), "w")
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)  # nothing but answers on the answer channel
    serve(sys.stdin, answers)


if __name__ == "__main__":
    main()
