"""``uwarm-hil run``'s parts: which bus, the nodes' command lines, the run folder, the
children's lifetime and stop order, the summary and the cause of the end."""
