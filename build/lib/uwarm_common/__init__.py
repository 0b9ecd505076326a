"""What the controller and the plant emulator both need: the arm model, the DBC codec, bus
set-up and timing statistics.  Neither role imports the other; both import this."""
