"""
What keeps a node alive whatever a peer publishes: every subscription callback runs guarded.

A message the node cannot use is refused where it is read (a malformed protocol message, a
map or goal that gives no world: each counted by its own name). Anything else a message
makes a callback raise — a value that overflows, a size that does not fit in memory, a bug a
hostile message reaches — is caught by the node's :class:`MessageGuard`: one throttled warning
naming the topic and the error, and a count per topic on ``/diagnostics``
(``messages refused: <topic>``). The callback's message is dropped; the node goes on.
"""

from __future__ import annotations

from collections import Counter
from typing import Callable, Dict

LOG_SECONDS = 5.0  # at most one warning per this many seconds


class GuardedCallback:
    """A subscription callback run by a :class:`MessageGuard` (``callback`` is the original)."""

    def __init__(self, guard: 'MessageGuard', topic: str, callback: Callable) -> None:
        self.guard, self.topic, self.callback = guard, topic, callback

    def __call__(self, message: object) -> None:
        """Run the callback on ``message``; a failure is refused by the guard, not raised."""
        try:
            self.callback(message)
        except Exception as error:  # whatever a message makes the callback raise
            self.guard.refuse(self.topic, error)


class MessageGuard:
    """
    The guard of one node's subscription callbacks; ``refused`` counts refusals per topic.

    ``warn`` logs a warning (e.g. a node logger's ``warning``, which takes
    ``throttle_duration_sec``).
    """

    def __init__(self, warn: Callable[..., None]) -> None:
        self.refused: Counter = Counter()
        self._warn = warn

    def wrap(self, topic: str, callback: Callable) -> GuardedCallback:
        """Return ``callback`` (a subscription's on ``topic``) run under this guard."""
        return GuardedCallback(self, topic, callback)

    def refuse(self, topic: str, error: Exception) -> None:
        """Count a message on ``topic`` refused for ``error`` and warn (throttled)."""
        self.refused[topic] += 1
        self._warn(
            f'refused a message on {topic}: {type(error).__name__}: {error} '
            f'({self.refused[topic]} refused on it so far)',
            throttle_duration_sec=LOG_SECONDS,
        )

    def diagnostic_values(self) -> Dict[str, int]:
        """Return ``messages refused: <topic>`` counts for /diagnostics."""
        refused = sorted(self.refused.items())
        return {f'messages refused: {topic}': count for topic, count in refused}
