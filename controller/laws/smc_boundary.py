"""Boundary-layer SMC, tau = tau_eq + K sat(s / phi): the conventional SMC's step with the
saturation switch (``controller.laws.smc`` holds both)."""

from __future__ import annotations

from controller.laws.smc import pd_step

__all__ = ["pd_step"]
