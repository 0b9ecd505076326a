"""Running the CLI as an unprivileged user (uid and gid 65534, ``setpriv``) from this checkout.

Root writes anywhere, so the tests that need a user who cannot write run the CLI as nobody.
That user must reach the checkout and the venv: a checkout under a private folder (``mktemp
-d`` makes mode 700) cannot be imported ("No module named uwarm_hil"), and those tests skip
with the folder that stops it rather than fail."""

from __future__ import annotations

import os
import shutil
import stat
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOBODY = 65534
AS_NOBODY = ["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups"]
R, X = 4, 1


def _bits(st: os.stat_result) -> int:
    """The rwx bits that apply to uid/gid 65534 (no supplementary groups)."""
    shift = 6 if st.st_uid == NOBODY else 3 if st.st_gid == NOBODY else 0
    return (st.st_mode >> shift) & 7


def why_nobody_cannot_read(path: Path) -> str | None:
    """None when uid 65534 can read ``path`` (and list it, a folder) and list its folder and
    traverse every folder above; else the first folder or file in the way and its mode."""
    path = path.resolve()
    wants = [(path, R | X if path.is_dir() else R), (path.parent, R | X)]
    wants += [(d, X) for d in path.parent.parents]
    for p, need in wants:
        st = p.stat()
        if _bits(st) & need != need:
            what = {R: "read", X: "enter", R | X: "list"}[need]
            return (f"uid {NOBODY} cannot {what} {p} (mode {stat.filemode(st.st_mode)}, "
                    f"owner {st.st_uid}): make the checkout readable (.ci/run does)")
    return None


def skip_unless_nobody_can_run_the_cli() -> None:
    """Skip unless root with setpriv, and the checkout and its venv's packages readable by
    uid 65534 (the interpreter is not checked: a venv's may sit in root's home and still
    start for nobody)."""
    if os.geteuid() != 0 or shutil.which("setpriv") is None:
        pytest.skip("needs root and setpriv to run as a user who cannot write the checkout")
    venv = Path(sys.prefix) / "pyvenv.cfg"
    for p in (ROOT / "uwarm_hil" / "cli.py", Path(sysconfig.get_paths()["purelib"]),
              *([venv] if venv.exists() else [])):
        if (why := why_nobody_cannot_read(p)) is not None:
            pytest.skip(why)
