"""The closed loop without a bus: the scalar simulation, its timing twin, both nodes in one
process (lockstep), the vectorised batch, and a trace's metrics."""
