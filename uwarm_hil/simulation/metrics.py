"""Tracking and chattering metrics of a closed-loop trace.

percent_tracking_error = 100 * RMS(e) / RMS(q_d - mean(q_d)), both joints pooled: the RMS
tracking error as a percentage of the RMS reference motion.  (The paper does not define its
"percentage of tracking error"; this is ours.)

Chattering: torque total variation per second, sum over joints, sum |tau_k+1 - tau_k| / T
[N m/s] with T = n * period; and the fraction of the (mean-removed) torque signal power above
50 Hz.

Steady state: the same TV, and the max |e| per joint, over the samples at t >= STEADY_AFTER_S
only.  The start is a transient in every run (q2d starts at 0.314 rad/s from rest; a model
observer learns its bias).  Measured at the operating point (configs/operating-point.toml,
20 s, +-30 % error, 0.2 m/s): the first second carries 30 % (paper plant) and 43 % (cylinder)
of the whole-run TV of 7.0 and 8.7 N m/s; after 2 s the TV is 5.2 and 5.3 N m/s.  2 s is the
rule, the same for every law and run; a run no longer than that has no steady-state value
(None).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

HF_CUTOFF_HZ = 50.0
STEADY_AFTER_S = 2.0  # [s] the start transient's end, for the steady-state metrics


def steady_start(n: int, period: float) -> int | None:
    """Index of the first sample at t >= STEADY_AFTER_S; None if fewer than 2 samples remain."""
    k0 = math.ceil(STEADY_AFTER_S / period - 1e-9)
    return k0 if n - k0 >= 2 else None


def tracking_metrics(t: np.ndarray, q: np.ndarray, qd_ref: np.ndarray, tau: np.ndarray,
                     period: float) -> dict[str, Any]:
    """q, qd_ref, tau: (n, 2) arrays."""
    e = qd_ref - q
    k0 = steady_start(len(e), period)
    return {
        "percent_tracking_error": float(100.0 * np.sqrt(np.mean(np.sum(e**2, axis=1)))
                                        / motion_rms(qd_ref)),
        "rms_error_rad": [float(v) for v in np.sqrt(np.mean(e**2, axis=0))],
        "max_error_rad": [float(v) for v in np.max(np.abs(e), axis=0)],
        "max_error_steady_rad": (None if k0 is None else
                                 [float(v) for v in np.max(np.abs(e[k0:]), axis=0)]),
        **torque_metrics(tau, period),
    }


def motion_rms(qd_ref: np.ndarray) -> float:
    """RMS of the mean-removed reference, both joints pooled: the error's yardstick."""
    motion = qd_ref - qd_ref.mean(axis=0)
    return float(np.sqrt(np.mean(np.sum(motion**2, axis=1))))


def torque_metrics(tau: np.ndarray, period: float) -> dict[str, Any]:
    """RMS, peak, total variation per second (whole run and steady state) and HF power
    fraction of an (n, 2) torque."""
    k0 = steady_start(len(tau), period)
    spectrum = np.abs(np.fft.rfft(tau - tau.mean(axis=0), axis=0)) ** 2
    freqs = np.fft.rfftfreq(len(tau), period)
    total_power = spectrum.sum()
    hf = spectrum[freqs > HF_CUTOFF_HZ].sum() / total_power if total_power > 0 else 0.0
    return {
        "torque_rms_nm": [float(v) for v in np.sqrt(np.mean(tau**2, axis=0))],
        "torque_peak_nm": [float(v) for v in np.max(np.abs(tau), axis=0)],
        "chattering_tv_nm_per_s": total_variation_rate(tau, period),
        "chattering_tv_steady_nm_per_s": (None if k0 is None else
                                          total_variation_rate(tau[k0:], period)),
        "torque_hf_power_fraction": float(hf),
    }


def total_variation_rate(tau: np.ndarray, period: float) -> float:
    """sum over joints of sum |tau_k+1 - tau_k|, divided by T = n * period [N m/s]."""
    return float(np.abs(np.diff(tau, axis=0)).sum() / (len(tau) * period))


def saturation_time_s(tau: np.ndarray, tau_max: tuple[float, float], period: float) -> float:
    """Time during which either joint's torque is at (or beyond) its actuator limit."""
    return float(np.count_nonzero(np.any(np.abs(tau) >= np.asarray(tau_max), axis=1)) * period)
