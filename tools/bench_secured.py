"""Encode + verify cost per 1 kHz cycle: classic E2E frames vs the secured CAN FD profile.

One cycle = pack one TORQUE_COMMAND and one ENCODER_FEEDBACK and accept both (what the two
nodes do between them each millisecond).  Prints medians of 7 runs; the ratio is from one run.
"""

from __future__ import annotations

import statistics
import time

from uwarm_common.codec import Receiver, Transmitter, load_codec
from uwarm_common.protocol import bound_receiver, bound_transmitter
from uwarm_common.secured import SecuredReceiver, SecuredTransmitter

KEY = bytes(range(16))
N = 5000


def _per_cycle_us(pairs) -> float:
    runs = []
    for _ in range(7):
        t0 = time.perf_counter_ns()
        for _ in range(N):
            for tx, rx in pairs:
                rx.accept(tx.pack())
        runs.append((time.perf_counter_ns() - t0) / N / 1000)
    return statistics.median(runs)


def main() -> None:
    classic, fd = load_codec(), load_codec("dbc/uwarm_fd_secoc.dbc")
    names = ("TORQUE_COMMAND", "ENCODER_FEEDBACK")
    plain = [(Transmitter(classic[n]), Receiver(classic[n])) for n in names]
    bound = []
    for n in names:
        tx = bound_transmitter(classic, n, 0)
        rx = bound_receiver(classic, n)
        rx.synchronise(0)
        bound.append((tx, rx))
    secured = [(SecuredTransmitter(fd[n], KEY), SecuredReceiver(fd[n], KEY)) for n in names]
    a, b, c = _per_cycle_us(plain), _per_cycle_us(bound), _per_cycle_us(secured)
    print(f"classic E2E          {a:7.1f} us per cycle")
    print(f"classic, epoch-bound {b:7.1f} us per cycle  ({b / a:.2f}x)")
    print(f"secured CAN FD       {c:7.1f} us per cycle  ({c / a:.2f}x)")


if __name__ == "__main__":
    main()
