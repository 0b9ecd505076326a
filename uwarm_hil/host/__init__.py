"""What this host grants a real-time loop: the static facts, the bare reference loop and
``uwarm-hil doctor``'s measurement."""
