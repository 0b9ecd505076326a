"""Moved to ``plant_emulator.physics.arm``; the old name stays for its importers in
uwarm_hil/ (other branches change those modules now; switch them after the merge)."""

from plant_emulator.physics.arm import Plant, PlantConfig

__all__ = ["Plant", "PlantConfig"]
