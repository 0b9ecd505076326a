"""The emulated underwater arm: dynamics, fixed-step integrator, encoder, and its CAN node."""
