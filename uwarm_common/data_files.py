"""Files shipped inside the package (``uwarm_common/data``): the DBC and the example configs.

In the repository these are symlinks to ``dbc/uwarm.dbc`` and the top-level
``*.example.toml`` files, the sources of truth; a wheel carries their contents.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

EXAMPLES = {"controller": "controller.example.toml", "plant": "plant.example.toml"}


def data_path(name: str) -> Path:
    """A real file path (the package is installed unzipped; cantools wants a path)."""
    return Path(str(resources.files("uwarm_common") / "data" / name))


def example_config(role: str) -> str:
    return (resources.files("uwarm_common") / "data" / EXAMPLES[role]).read_text("utf-8")
