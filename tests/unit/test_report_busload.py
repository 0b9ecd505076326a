"""The report's bus-load figure on a CAN FD log (a ``--fd`` run's bus.log), against bit counts
written out by hand from the frame formats, not from the project's busload formulas."""

from __future__ import annotations

from pathlib import Path

import pytest

from uwarm_hil.reporting.busload_figure import bus_load_figure, read_bus_load

# Classic data frame, 11-bit ID, 8 data bytes (ISO 11898-1):
#   stuffed region: SOF 1 + ID 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + data 64 + CRC 15 = 98 bits;
#   worst case, a stuff bit after the first 5 equal bits and after every 4 more: after bits
#   5, 9, ..., 97 = 24 stuff bits;
#   CRC delimiter 1 + ACK 1 + ACK delimiter 1 + EOF 7 + IFS 3 = 13.
CLASSIC_8 = 98 + 24 + 13  # 135, all at the nominal rate

# CAN FD frame, 11-bit ID, 16 data bytes, bit-rate switch (ISO 11898-1:2015):
#   arbitration phase, nominal rate: SOF 1 + ID 11 + RRS 1 + IDE 1 + FDF 1 + res 1 + BRS 1 = 17,
#   worst-case stuff bits after bits 5, 9, 13, 17 = 4 (the one after BRS counted at the
#   nominal rate, the longer bit, so the figure stays an upper bound), and after the CRC:
#   CRC delimiter 1 + ACK 1 + ACK delimiter 1 + EOF 7 + IFS 3 = 13;
FD_16_NOMINAL = 17 + 4 + 13  # 34
#   data phase: ESI 1 + DLC 4 + data 128 = 133; the dynamic stuffing goes on over bits
#   18..150 of the stuffed region: stuff bits after bits 21, 25, ..., 149 = 33; then the stuff
#   count 4 (3-bit Gray code + parity), CRC-17 (up to 16 data bytes) 17, and the fixed stuff
#   bits, one before the stuff count and one after every 4 bits of the 21 bits of count + CRC
#   (before bits 1, 5, 9, 13, 17, 21) = 6.
FD_16_DATA = 133 + 33 + 4 + 17 + 6  # 193

PAYLOAD_16 = "00112233445566778899AABBCCDDEEFF"
PAYLOAD_8 = "0011223344556677"
T0 = 1000.0  # small: a float keeps the microseconds exact enough for rel 1e-6


def _log(tmp_path: Path, lines: list[tuple[float, str]]) -> Path:
    """A candump log written by hand (not by python-can's writer): FD frames as ID##FLAGS."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "bus.log").write_text("".join(f"({T0 + t:.6f}) vcan0 {frame} R\n"
                                         for t, frame in lines))
    return run


@pytest.fixture
def fd_run(tmp_path: Path) -> Path:
    lines = []
    for k in range(4):  # the two secured 1 kHz streams, every ms, bit-rate switch (flags 1)
        lines += [(k * 1e-3, f"101##1{PAYLOAD_16}"), (k * 1e-3 + 2e-4, f"100##1{PAYLOAD_16}")]
    lines += [(1e-3 + 5e-4, f"204#{PAYLOAD_8}"),  # a classic challenge frame
              (2e-3 + 5e-4, f"102##0{PAYLOAD_16}"),  # an FD frame without bit-rate switch
              (4e-3, f"200#{PAYLOAD_8}")]  # a classic status frame, last
    return _log(tmp_path, sorted(lines))


def _expect(frames: int, nominal_bits: int, data_bits: int, span: float, nominal: float,
            data: float) -> float:
    return 100 * frames * (nominal_bits / nominal + data_bits / data) / span


def test_an_fd_log_is_costed_by_each_frame_s_own_format(fd_run: Path) -> None:
    load = read_bus_load(fd_run)
    assert load is not None
    span = 4e-3  # first frame at 0, last at 4 ms
    assert load.span_s == pytest.approx(span, rel=1e-6)
    assert load.fd_frames == 9 and load.data_bitrate == 2_000_000
    assert not load.data_bitrate_named
    expected_1m = {
        "TORQUE_COMMAND": _expect(4, FD_16_NOMINAL, FD_16_DATA, span, 1e6, 2e6),
        "ENCODER_FEEDBACK": _expect(4, FD_16_NOMINAL, FD_16_DATA, span, 1e6, 2e6),
        "CONTROLLER_CHALLENGE": _expect(1, CLASSIC_8, 0, span, 1e6, 2e6),
        "CONTROLLER_STATUS": _expect(1, CLASSIC_8, 0, span, 1e6, 2e6),
        # no bit-rate switch: the whole frame at the nominal rate
        "0x102": _expect(1, FD_16_NOMINAL + FD_16_DATA, 0, span, 1e6, 2e6),
    }
    assert set(load.messages) == set(expected_1m)
    for name, percent in expected_1m.items():
        assert load.percent(name, 1e6) == pytest.approx(percent, rel=1e-6), name
    # 500 kbit/s nominal: the nominal part doubles, the 2 Mbit/s data phase does not
    assert load.percent("TORQUE_COMMAND", 5e5) == pytest.approx(
        _expect(4, FD_16_NOMINAL, FD_16_DATA, span, 5e5, 2e6), rel=1e-6)
    assert load.total_percent(1e6) == pytest.approx(sum(expected_1m.values()), rel=1e-6)
    # the figure itself is drawn from these numbers
    figure = bus_load_figure(fd_run)
    assert figure == fd_run / "busload.png" and figure.stat().st_size > 10_000


def test_the_run_s_data_bitrate_and_simulated_time_are_used(fd_run: Path) -> None:
    load = read_bus_load(fd_run, simulated_s=1.0, data_bitrate=5_000_000)
    assert load is not None and load.data_bitrate_named and load.span_s == 1.0
    assert load.percent("ENCODER_FEEDBACK", 1e6) == pytest.approx(
        _expect(4, FD_16_NOMINAL, FD_16_DATA, 1.0, 1e6, 5e6), rel=1e-9)


def test_a_classic_log_is_costed_as_classic_frames_only(tmp_path: Path) -> None:
    run = _log(tmp_path, [(0.0, f"100#{PAYLOAD_8}"), (1e-3, f"101#{PAYLOAD_8}"),
                          (2e-3, f"100#{PAYLOAD_8}")])
    load = read_bus_load(run)
    assert load is not None and load.fd_frames == 0
    assert load.percent("TORQUE_COMMAND", 5e5) == pytest.approx(
        _expect(2, CLASSIC_8, 0, 2e-3, 5e5, 2e6), rel=1e-6)
