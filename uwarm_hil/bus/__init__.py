"""The launcher's side of a live bus: the recorder (bus.log), the live monitor, the operator
link and the bus-load budget."""
