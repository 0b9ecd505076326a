"""``uwarm-hil keygen FILE``: a new AES-128 key in a new file of mode 600.

32 hex digits from the system's random source.  The same file serves every node and tool:
``--key-file FILE`` (uwarm-controller, uwarm-plant, uwarm-hil operator and run),
``key_file = "FILE"`` in a node's TOML, or ``UWARM_KEY_FILE=FILE`` in the environment.  A
second key for the secured frame profiles (``--frame-key-file``, $UWARM_FD_KEY_FILE) is made
the same way.  An existing file is never overwritten.
"""

from __future__ import annotations

import argparse
import os
import secrets
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="the key file to create (must not exist)")


def main(args: argparse.Namespace) -> int:
    path = Path(args.file)
    try:  # O_EXCL: never another file's contents replaced, never a symlink followed
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        print(f"error: {path}: exists; a key file is never overwritten (remove it first, or "
              "name a new file)", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {path}: cannot create it ({exc.strerror}); expected a new file in a "
              "writable folder", file=sys.stderr)
        return 2
    with os.fdopen(fd, "w") as out:
        os.fchmod(out.fileno(), 0o600)  # whatever the umask left
        out.write(secrets.token_hex(16) + "\n")
    where = path.resolve()  # the nodes may start in another folder
    # the same key format serves two uses; a frames key given as --key-file would be the
    # operator's (issue 26: `keygen frames.key` named only the operator's three ways)
    print(f"wrote {path} (AES-128 key, mode 600); as the operator key give it with --key-file "
          f"{where}, key_file in a node's config, or UWARM_KEY_FILE={where}; as the secured "
          f"frames' key with --frame-key-file {where} or UWARM_FD_KEY_FILE={where}",
          file=sys.stderr)
    return 0
