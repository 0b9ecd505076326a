"""The SM-PIDFC controller: pure control laws, the fuzzy gain tuner, and its CAN node."""
