"""Encode + verify cost per 1 kHz cycle: classic E2E frames vs the secured CAN FD and classic
profiles.

One cycle = pack one TORQUE_COMMAND and one ENCODER_FEEDBACK and accept both (what the two
nodes do between them each millisecond).  The variants run interleaved, 9 rounds of 5000
cycles each, in one process; printed: the median per-cycle time and the median of the
per-round ratios to the classic profile (so a noisy neighbour hits all variants alike).
"""

from __future__ import annotations

import statistics
import time

from uwarm_common.codec import Receiver, Transmitter, load_codec
from uwarm_common.protocol import bound_receiver, bound_transmitter
from uwarm_common.secured import (
    ClassicSecuredReceiver,
    ClassicSecuredTransmitter,
    SecuredReceiver,
    SecuredTransmitter,
)

KEY = bytes(range(16))
N = 5000


class AuthenticatedPair:
    """ENCODER_FEEDBACK + its ENCODER_AUTH frame as one (tx, rx) step: pack both, hold the
    frame, verify the pair (what the plant and the controller do each period)."""

    def __init__(self, tx: ClassicSecuredTransmitter, rx: ClassicSecuredReceiver) -> None:
        self.tx, self.rx, self.t = tx, rx, 0

    def pack(self) -> bytearray:
        return self.tx.pack()

    def accept(self, data: bytearray) -> None:
        self.t += 1_000_000
        self.rx.hold(data, self.t)
        self.rx.authenticate(self.tx.auth_buffer, self.t + 20_000)


def _once_us(pairs) -> float:
    t0 = time.perf_counter_ns()
    for _ in range(N):
        for tx, rx in pairs:
            rx.accept(tx.pack())
    return (time.perf_counter_ns() - t0) / N / 1000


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
    clock = [0]

    def clock_us() -> int:  # deterministic, advancing: every frame is inside the window
        clock[0] += 500
        return clock[0]

    timed = [(SecuredTransmitter(fd[n], KEY, clock_us=clock_us),
              SecuredReceiver(fd[n], KEY, clock_us=clock_us, window_us=10**9)) for n in names]
    # secured classic: TORQUE_COMMAND with truncated freshness + 24-bit MAC, the feedback
    # epoch-bound (as the profile runs them); the receiver's clock follows the sender's value
    secoc = load_codec("dbc/uwarm_classic_secoc.dbc")
    tq_tx = ClassicSecuredTransmitter(secoc["TORQUE_COMMAND"], KEY, 16, freshness=1 << 40)
    tq_rx = ClassicSecuredReceiver(secoc["TORQUE_COMMAND"], KEY, 16, clock_ms=lambda: tq_tx.full)
    tq_rx.synchronise(tq_tx.epoch)
    fb_tx = bound_transmitter(secoc, "ENCODER_FEEDBACK", 0)
    fb_rx = bound_receiver(secoc, "ENCODER_FEEDBACK")
    fb_rx.synchronise(0)
    secured_classic = [(tq_tx, tq_rx), (fb_tx, fb_rx)]
    # and the feedback authenticated by ENCODER_AUTH (the profile as it runs now)
    fb = secoc["ENCODER_FEEDBACK"]
    fa_tx = ClassicSecuredTransmitter(fb, KEY, 16, freshness=1 << 40,
                                      authenticator=secoc["ENCODER_AUTH"])
    fa_rx = ClassicSecuredReceiver(fb, KEY, 16, clock_ms=lambda: fa_tx.full,
                                   authenticator=secoc["ENCODER_AUTH"])
    fa_rx.synchronise(fa_tx.epoch)
    pair = AuthenticatedPair(fa_tx, fa_rx)
    feedback_auth = [(tq_tx, tq_rx), (pair, pair)]
    variants = {"classic E2E": plain, "classic, epoch-bound": bound,
                "secured classic (torque MAC)": secured_classic,
                "secured classic (+ ENCODER_AUTH)": feedback_auth,
                "secured CAN FD (counter FV)": secured, "secured CAN FD (clock FV)": timed}
    rounds: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(9):
        for name, pairs in variants.items():
            rounds[name].append(_once_us(pairs))
    assert fa_rx.accepted == fa_rx.auth_accepted == 9 * N and not sum(fa_rx.rejected)
    base = rounds["classic E2E"]
    for name, times in rounds.items():
        ratio = statistics.median(t / b for t, b in zip(times, base, strict=True))
        print(f"{name:32s} {statistics.median(times):7.1f} us per cycle  ({ratio:.2f}x)")


if __name__ == "__main__":
    main()
