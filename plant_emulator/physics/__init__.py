"""The emulated arm's physics, no I/O: the equations of motion (``dynamics``), the fixed-step
integrator, the water current, the encoder, and the arm that steps them (``arm``)."""
