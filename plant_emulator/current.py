"""Moved to ``plant_emulator.physics.current``; the old name stays for its importers in
uwarm_hil/ (other branches change those modules now; switch them after the merge)."""

from plant_emulator.physics.current import Current, CurrentConfig

__all__ = ["Current", "CurrentConfig"]
