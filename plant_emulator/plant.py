"""Moved to ``plant_emulator.physics.arm``; this name stays for modules not yet moved over."""

from plant_emulator.physics.arm import Plant, PlantConfig

__all__ = ["Plant", "PlantConfig"]
