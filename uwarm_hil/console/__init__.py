"""``uwarm-hil monitor``: a browser console for a running rig.

A passive node in its own process (never inside a 1 kHz loop): it decodes the bus with the
project's decoders (``live``), serves one page with a vendored chart library on 127.0.0.1
behind a random token (``server``), pushes min/max-decimated signals over a websocket at
about 30 Hz, and carries out the operator panel's commands through `uwarm-hil operator`'s
code (``panel``).
"""
