"""Boundary-layer SMC, tau = tau_eq + K sat(s / phi): the conventional SMC's loop with the
saturation switch (``controller.laws.smc`` holds both)."""

from __future__ import annotations

from controller.laws.smc import BoundaryLayerSmc, boundary_layer

__all__ = ["BoundaryLayerSmc", "boundary_layer"]
