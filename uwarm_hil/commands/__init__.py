"""One module per ``uwarm-hil`` subcommand: its parser and a thin ``main`` over the library
rooms beside this one (cantools' ``subparsers/`` is the model)."""
