"""The launcher and experiments (``uwarm-hil``): it alone may use both roles' packages."""
