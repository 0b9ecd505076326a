"""``uwarm-hil xcp get|set NAME ...``: read or calibrate the controller over XCP on CAN.

A master over pyxcp (``pip install pyxcp``; the ``dev`` extra has it), addressing by the A2L
the way calibration tools do: the names, addresses and limits come from ``--a2l`` (the file
``uwarm-hil a2l`` writes), not from this project's code.  ``set`` unlocks with the operator
key (seed & key), writes every value of the parameter in one block transfer (both joints
change at one cycle boundary), and reads it back.  The controller refuses, and this tool
says so in one line: a value outside the A2L's limits, a parameter that is not live-safe
while ACTIVE, a key that is not the controller's.
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import struct
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uwarm_common.bus import add_bus_arguments
from uwarm_common.cli_support import add_key_file_argument, open_bus_or_exit
from uwarm_common.secoc import KEY_ENV, load_key
from uwarm_common.sockets import grow_receive_buffer, socket_of
from uwarm_common.udp_filters import filter_ids

ERRORS = {0x22: "ERR_OUT_OF_RANGE", 0x23: "ERR_WRITE_PROTECTED", 0x24: "ERR_ACCESS_DENIED",
          0x25: "ERR_ACCESS_LOCKED", 0x29: "ERR_SEQUENCE"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_bus_arguments(p)
    p.add_argument("action", choices=("get", "set"))
    p.add_argument("name", help="a CHARACTERISTIC or MEASUREMENT of the A2L")
    p.add_argument("values", nargs="*", type=float, help="set: one value per element")
    p.add_argument("--a2l", default="uwarm.a2l", help="the A2L (default uwarm.a2l)")
    p.add_argument("--ids", default="0x7E0,0x7E1", metavar="RX,TX",
                   help="the controller's XCP IDs (default 0x7E0,0x7E1)")
    p.add_argument("--timeout", type=float, default=30.0,
                   help="seconds to wait for the controller's CONNECT answer (default 30)")
    add_key_file_argument(p, default=os.environ.get(KEY_ENV))


def a2l_object(text: str, name: str) -> dict[str, Any] | None:
    """Address, element count, limits and unit of ``name`` in the A2L text."""
    c = re.search(rf"/begin CHARACTERISTIC {re.escape(name)} \"[^\"]*\" (\w+) (0x[0-9A-Fa-f]+)"
                  rf" \S+ \S+ \S+ (\S+) (\S+)(.*?)/end CHARACTERISTIC", text, re.S)
    if c:
        dim = re.search(r"MATRIX_DIM (\d+)", c.group(5))
        unit = re.search(r'PHYS_UNIT "([^"]*)"', c.group(5))
        return {"address": int(c.group(2), 16), "count": int(dim.group(1)) if dim else 1,
                "lower": float(c.group(3)), "upper": float(c.group(4)), "writable": True,
                "format": "<f", "unit": unit.group(1) if unit else ""}
    m = re.search(rf"/begin MEASUREMENT {re.escape(name)} \"[^\"]*\" (\w+)(.*?)"
                  r"/end MEASUREMENT", text, re.S)
    if m:
        address = re.search(r"ECU_ADDRESS (0x[0-9A-Fa-f]+)", m.group(2))
        unit = re.search(r'PHYS_UNIT "([^"]*)"', m.group(2))
        fmt = {"FLOAT32_IEEE": "<f", "ULONG": "<I", "UBYTE": "<B"}.get(m.group(1))
        if address is None or fmt is None:
            return None
        return {"address": int(address.group(1), 16), "count": 1, "writable": False,
                "format": fmt, "unit": unit.group(1) if unit else ""}
    return None


def main(args: argparse.Namespace) -> int:
    try:
        from pyxcp.config import create_application_from_config
        from pyxcp.master import Master
    except ImportError:
        print("error: uwarm-hil xcp needs pyxcp (pip install pyxcp)", file=sys.stderr)
        return 1
    try:
        text = Path(args.a2l).read_text(encoding="latin-1")
    except OSError as exc:
        print(f"error: --a2l {args.a2l}: {exc.strerror} (write it with `uwarm-hil a2l > "
              f"{args.a2l}`)", file=sys.stderr)
        return 2
    obj = a2l_object(text, args.name)
    if obj is None:
        print(f"error: {args.name} is no CHARACTERISTIC or MEASUREMENT of {args.a2l}",
              file=sys.stderr)
        return 2
    if args.action == "set" and (not obj["writable"] or len(args.values) != obj["count"]):
        print(f"error: set {args.name}: expected {obj['count']} value(s) of a CHARACTERISTIC",
              file=sys.stderr)
        return 2
    key = load_key(args.key_file) if args.action == "set" and args.key_file else None
    rx, tx = (int(i, 0) for i in args.ids.split(","))
    app = create_application_from_config(
        {"General": {"diagnostics_on_failure": False},  # our one line says what failed
         "Transport": {"layer": "CAN", "timeout": 2.0,
                       "CAN": {"can_id_master": rx, "can_id_slave": tx}}},
        log_level=logging.CRITICAL)
    logging.getLogger("pyxcp").setLevel(logging.CRITICAL)
    bus = open_bus_or_exit(args)
    # pyxcp reads what its bus gives it in Python, one frame at a time: on the isolated bus
    # the kernel keeps the pair's cyclic frames from it (as SocketCAN's filters do), and a
    # roomy buffer rides out a loaded host's pauses
    filter_ids(bus, (tx,))
    grow_receive_buffer(socket_of(bus), 8 << 20)
    try:
        with Master("can", config=app, transport_layer_interface=bus) as x:
            return _run(x, args, obj, key)
    finally:
        bus.shutdown()


def _run(x: Any, args: argparse.Namespace, obj: dict[str, Any], key: bytes | None) -> int:
    size = struct.calcsize(obj["format"])
    unit = f" {obj['unit']}" if obj["unit"] not in ("", "-") else ""
    if not _connect(x, args.timeout):
        print(f"error: no XCP answer from the controller within {args.timeout:g} s (is it "
              f"running with --xcp, on this bus, with IDs {args.ids}?)", file=sys.stderr)
        return 1
    try:
        before = _read(x, obj, size)
        if args.action == "get":
            print(f"{args.name} = {' '.join(f'{v:g}' for v in before)}{unit}")
            x.disconnect()
            return 0
        if key is None:
            print("error: set needs the operator key (--key-file or $UWARM_KEY_FILE)",
                  file=sys.stderr)
            return 2
        x.seed_n_key_function = _key_function(key)
        x.cond_unlock("calpag")
        data = struct.pack(f"<{obj['count']}f", *args.values)
        x.setMta(obj["address"])
        if len(data) <= 6:
            x.download(data)
        else:  # one block: DOWNLOAD, then DOWNLOAD_NEXT (pyxcp's push splits it wrongly)
            x.download(data[:6], block_mode_length=len(data))
            x.downloadNext(data[6:], len(data) - 6, last=True)
        after = _read(x, obj, size)
        x.disconnect()
    except Exception as exc:  # noqa: BLE001 - pyxcp raises its own SystemExit on a refusal
        code = getattr(exc, "error_code", None)
        why = ERRORS.get(int(code), f"0x{int(code):02X}") if code is not None else \
            f"{type(exc).__name__}: {exc}"
        print(f"refused: {args.action} {args.name}: {why}", file=sys.stderr)
        return 1
    print(f"{args.name}: {' '.join(f'{v:g}' for v in before)} -> "
          f"{' '.join(f'{v:g}' for v in after)}{unit}")
    return 0


def _connect(x: Any, seconds: float) -> bool:
    """CONNECT until it is answered or ``seconds`` passed (the controller may be starting)."""
    end = time.monotonic() + seconds
    while True:
        try:
            x.connect()
            return True
        except Exception:  # noqa: BLE001 - pyxcp's timeout, after its own retries
            if time.monotonic() >= end:
                return False


def _read(x: Any, obj: dict[str, Any], size: int) -> list[float]:
    x.setMta(obj["address"])
    data = x.upload(size * obj["count"])
    return [struct.unpack_from(obj["format"], data, i * size)[0] for i in range(obj["count"])]


def _key_function(key: bytes) -> Callable[[int, bytes], bytes]:
    """The controller's seed & key rule: AES-CMAC(key, label | resource | seed), 6 bytes."""
    from uwarm_common.secoc import cmac

    def compute(resource: int, seed: bytes) -> bytes:
        return cmac(key, b"uwarm-xcp-unlock" + bytes((resource,)) + bytes(seed))[:6]
    return compute
