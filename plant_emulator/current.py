"""Moved to ``plant_emulator.physics.current``; this name stays for modules not yet moved over."""

from plant_emulator.physics.current import Current, CurrentConfig

__all__ = ["Current", "CurrentConfig"]
