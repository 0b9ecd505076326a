"""The report's bus-load figure: each message's share of the bus, counted from bus.log.

Each logged frame is costed by its own format, worst-case bit stuffing (``uwarm-hil busload``'s
frame formulas): a classic frame at the nominal bit rate; a CAN FD frame (a ``--fd`` run's
1 kHz streams) partly at the nominal rate (arbitration, ACK, EOF) and, with bit-rate switch,
partly at the data-phase rate (ESI, DLC, data, stuff count, CRC).  The data-phase rate is the
run's ``--data-bitrate`` when it named one, else ``uwarm-hil busload``'s default, 2 Mbit/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uwarm_common.codec import load_codec
from uwarm_hil.bus.busload import fd_frame_bits_worst_case, frame_bits_worst_case
from uwarm_hil.reporting.numfmt import sig3

NOMINAL_RATES = (500_000, 1_000_000)  # the figure's two bars per message
DEFAULT_DATA_BITRATE = 2_000_000  # uwarm-hil busload --data-bitrate's default
# an FD frame with a 29-bit ID: SRR, IDE and the 18-bit extension before RRS (19 bits, up to
# 4 more stuff bits), all in the arbitration phase
FD_EXTENDED_EXTRA_BITS = 19 + 4


def frame_bits(msg: Any) -> tuple[int, int]:
    """(bits at the nominal rate, bits at the data-phase rate) of one logged frame."""
    if not msg.is_fd:
        return frame_bits_worst_case(len(msg.data), msg.is_extended_id), 0
    nominal, data = fd_frame_bits_worst_case(len(msg.data))
    if msg.is_extended_id:
        nominal += FD_EXTENDED_EXTRA_BITS
    if not msg.bitrate_switch:  # no BRS: the data phase runs at the nominal rate too
        return nominal + data, 0
    return nominal, data


@dataclass
class MessageBits:
    frames: int = 0
    nominal_bits: int = 0
    data_bits: int = 0

    def share(self, span_s: float, nominal_rate: float, data_rate: float) -> float:
        """The fraction of the bus's time this message took over ``span_s``."""
        return (self.nominal_bits / nominal_rate
                + self.data_bits / max(data_rate, nominal_rate)) / span_s


@dataclass
class BusLoad:
    messages: dict[str, MessageBits] = field(default_factory=dict)
    span_s: float = 0.0
    simulated: bool = False  # span is a lockstep run's simulated duration
    data_bitrate: int = DEFAULT_DATA_BITRATE
    data_bitrate_named: bool = False  # the run gave --data-bitrate
    fd_frames: int = 0

    def percent(self, name: str, nominal_rate: float) -> float:
        return 100 * self.messages[name].share(self.span_s, nominal_rate, self.data_bitrate)

    def total_percent(self, nominal_rate: float) -> float:
        return sum(self.percent(n, nominal_rate) for n in self.messages)


def read_bus_load(run: Path, simulated_s: float | None = None,
                  data_bitrate: int | None = None) -> BusLoad | None:
    """Bits per message in ``run``/bus.log; None without a log or with less than two frame
    times.  ``simulated_s``: a lockstep run's simulated duration -- it runs faster (or slower)
    than real time, so its load is per simulated second, what the same traffic would need
    live.  ``data_bitrate``: the run's CAN FD data-phase rate, if it named one."""
    log = run / "bus.log"
    if not log.exists():
        return None
    import can

    codec = load_codec()  # names only: the secured DBC keeps the classic IDs and names
    load = BusLoad(data_bitrate=data_bitrate or DEFAULT_DATA_BITRATE,
                   data_bitrate_named=bool(data_bitrate), simulated=bool(simulated_s))
    first = last = None
    with can.LogReader(str(log)) as reader:
        for msg in reader:
            name = codec.by_id[msg.arbitration_id].name if msg.arbitration_id in codec.by_id \
                else f"0x{msg.arbitration_id:03X}"
            bits = load.messages.setdefault(name, MessageBits())
            nominal, data = frame_bits(msg)
            bits.frames += 1
            bits.nominal_bits += nominal
            bits.data_bits += data
            load.fd_frames += bool(msg.is_fd)
            first = msg.timestamp if first is None else first
            last = msg.timestamp
    if not load.messages or first is None or last is None or last <= first:
        return None
    load.span_s = simulated_s if simulated_s else last - first
    return load


def _rate_text(rate: int) -> str:
    return f"{rate // 1000} kbit/s" if rate < 1_000_000 else f"{rate / 1e6:g} Mbit/s"


def bus_load_figure(run: Path, simulated_s: float | None = None,
                    data_bitrate: int | None = None) -> Path | None:
    """``run``/busload.png: the load per message at 500 kbit/s and 1 Mbit/s (see
    ``read_bus_load``); None when there is nothing to draw."""
    load = read_bus_load(run, simulated_s, data_bitrate)
    if load is None:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    span = load.span_s
    per = "simulated second (lockstep)" if load.simulated else "second"
    data_note = ""
    if load.fd_frames:
        data_note = (f" + {_rate_text(load.data_bitrate)} FD data phase"
                     + ("" if load.data_bitrate_named else " (assumed)"))
    names = sorted(load.messages, key=lambda k: -(load.percent(k, 1e6)))
    y = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(names) + 1.6))
    for offset, rate, colour in ((-0.2, NOMINAL_RATES[0], "tab:orange"),
                                 (0.2, NOMINAL_RATES[1], "tab:blue")):
        bars = ax.barh(y + offset, [load.percent(n, rate) for n in names], height=0.4,
                       color=colour, label=f"% of {_rate_text(rate)}{data_note}")
        ax.bar_label(bars, fmt="%.3g", fontsize=7, padding=2)
    ax.set_yticks(y, names)
    ax.set(xlabel=f"bus load [%] (bits per {per}, mean over {span:.3g} s, worst-case "
                  "bit stuffing)",
           title=f"bus load by message: total {sig3(load.total_percent(NOMINAL_RATES[0]))} % "
                 f"of 500 kbit/s, {sig3(load.total_percent(NOMINAL_RATES[1]))} % of 1 Mbit/s"
                 + (f"\n(CAN FD frames: data phase at {_rate_text(load.data_bitrate)}"
                    + (")" if load.data_bitrate_named else ", assumed: the run named none)")
                    if load.fd_frames else ""))
    ax.legend(fontsize=8, loc="lower right")
    ax.invert_yaxis()
    fig.tight_layout()
    out = run / "busload.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
