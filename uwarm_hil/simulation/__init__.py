"""The closed loop without a bus: the scalar simulation, its timing twin, both nodes in one
process (lockstep) and the vectorised batch."""
