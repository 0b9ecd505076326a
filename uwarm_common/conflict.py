"""Second-talker detection: CAN has no sender address, so a node notices another sender by
what it sees.

* ``OwnIdWatch``: frames on an ID only we send.  Where the bus loops our own frames back
  (udp_multicast) each must be byte-equal to one we sent recently; any other frame on our ID
  was sent by someone else.
* ``InterleaveWatch``: a peer's stream that suddenly carries repeats, replays, counter
  jumps or (secured profile) frames that fail their MAC: two senders interleaving.
  Isolated duplicates or reordering (a noisy bus) stay well under the threshold; an
  interleaved second stream makes every other frame one.
"""

from __future__ import annotations

from uwarm_common.codec import Status

# BAD_MAC (secured profile): a frame with a valid CRC that fails its MAC was made by a sender
# without the key (corruption that slips past the CRC-8 is ~1 in 256 corrupted frames)
SUSPICIOUS = frozenset((Status.STALE, Status.REPLAYED, Status.COUNTER_JUMP, Status.BAD_MAC))


class OwnIdWatch:
    def __init__(self, remember: int = 16) -> None:
        self._sent = [-1] * remember  # recent payloads as ints (no allocation per frame)
        self._next = 0
        self.foreign = 0

    def sent(self, data: bytes | bytearray) -> None:
        self._sent[self._next] = int.from_bytes(data, "little") | (len(data) << 512)
        self._next = (self._next + 1) % len(self._sent)

    def seen(self, data: bytes | bytearray) -> bool:
        """A frame on our own ID arrived; True if we did not send it."""
        if (int.from_bytes(data, "little") | (len(data) << 512)) in self._sent:
            return False
        self.foreign += 1
        return True


class InterleaveWatch:
    """Armed once ``window`` frames of the stream have been accepted: at start-up a node finds
    the peer's frames queued from before it listened (old epochs, REPLAYED), not a second
    talker."""

    def __init__(self, window: int = 64, threshold: int = 8) -> None:
        self._ring = [False] * window
        self._next = 0
        self._count = 0
        self.threshold = threshold
        self.tripped = 0
        self._warmup = window

    def observe(self, status: int) -> bool:
        """One frame's verdict on the watched stream; True when the window says conflict."""
        if self._warmup:
            self._warmup -= status == Status.OK
            return False
        suspicious = status in SUSPICIOUS
        ring, i = self._ring, self._next
        self._count += suspicious - ring[i]
        ring[i] = suspicious
        self._next = (i + 1) % len(ring)
        if self._count >= self.threshold:
            self.tripped += 1
            return True
        return False
