"""The plant's I/O per bus profile (the only modules of the plant that know frames): the
contract the node sees (``contract``), the DBC profile (``dbc``, its frames in ``dbc_link``),
CiA 402 (``cia402``: the cyclic SYNC/PDO path, ``cia402_bringup``: NMT, SDO, heartbeat), and
the bus fault injector both use (``faults``)."""
