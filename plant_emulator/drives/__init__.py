"""What a drive does on its own, no bus: the DBC profile's command watchdog and e-stop latch
(``guard``), the CiA 402 drive's device control (``cia402``)."""
