"""Write dbc/uwarm_cia402_pdo.dbc from the PDO mapping in uwarm_common/cia402_pdo.py."""

from __future__ import annotations

import sys

from uwarm_common.cia402_pdo import PDO_DBC_PATH, pdo_dbc_text

if __name__ == "__main__":
    PDO_DBC_PATH.write_text(pdo_dbc_text())
    print(f"wrote {PDO_DBC_PATH}", file=sys.stderr)
