"""Tracking and chattering metrics of a closed-loop trace.

percent_tracking_error = 100 * RMS(e) / RMS(q_d - mean(q_d)), both joints pooled: the RMS
tracking error as a percentage of the RMS reference motion.  (The paper does not define its
"percentage of tracking error"; this is ours.)

Chattering: torque total variation per second, sum over joints, sum |tau_k+1 - tau_k| / T
[N m/s]; and the fraction of the (mean-removed) torque signal power above 50 Hz.
"""

from __future__ import annotations

from typing import Any

import numpy as np

HF_CUTOFF_HZ = 50.0


def tracking_metrics(t: np.ndarray, q: np.ndarray, qd_ref: np.ndarray, tau: np.ndarray,
                     period: float) -> dict[str, Any]:
    """q, qd_ref, tau: (n, 2) arrays."""
    e = qd_ref - q
    return {
        "percent_tracking_error": float(100.0 * np.sqrt(np.mean(np.sum(e**2, axis=1)))
                                        / motion_rms(qd_ref)),
        "rms_error_rad": [float(v) for v in np.sqrt(np.mean(e**2, axis=0))],
        "max_error_rad": [float(v) for v in np.max(np.abs(e), axis=0)],
        **torque_metrics(tau, period),
    }


def motion_rms(qd_ref: np.ndarray) -> float:
    """RMS of the mean-removed reference, both joints pooled: the error's yardstick."""
    motion = qd_ref - qd_ref.mean(axis=0)
    return float(np.sqrt(np.mean(np.sum(motion**2, axis=1))))


def torque_metrics(tau: np.ndarray, period: float) -> dict[str, Any]:
    """RMS, peak, total variation per second and HF power fraction of an (n, 2) torque."""
    duration = len(tau) * period
    dtau = np.abs(np.diff(tau, axis=0))
    spectrum = np.abs(np.fft.rfft(tau - tau.mean(axis=0), axis=0)) ** 2
    freqs = np.fft.rfftfreq(len(tau), period)
    total_power = spectrum.sum()
    hf = spectrum[freqs > HF_CUTOFF_HZ].sum() / total_power if total_power > 0 else 0.0
    return {
        "torque_rms_nm": [float(v) for v in np.sqrt(np.mean(tau**2, axis=0))],
        "torque_peak_nm": [float(v) for v in np.max(np.abs(tau), axis=0)],
        "chattering_tv_nm_per_s": float(dtau.sum() / duration),
        "torque_hf_power_fraction": float(hf),
    }


def saturation_time_s(tau: np.ndarray, tau_max: tuple[float, float], period: float) -> float:
    """Time during which either joint's torque is at (or beyond) its actuator limit."""
    return float(np.count_nonzero(np.any(np.abs(tau) >= np.asarray(tau_max), axis=1)) * period)
