"""
A node's protocol messages read for its callbacks: decoded while the node is active.

A message that does not read as its record (MalformedMessageError, from
:mod:`psomdp_ros.conversions`) is counted (``malformed``, on /diagnostics) and warned of,
throttled per kind of message; the callback only ever sees records.
"""

from __future__ import annotations

from typing import Callable, TypeVar

from psomdp_core.execution.checkin_protocol import MalformedMessageError
from psomdp_ros.log_lines import NodeLog, warning

Record = TypeVar('Record')


class ProtocolReader:
    """Reads protocol messages while ``active()``; warns through ``node_log`` of malformed ones."""

    def __init__(self, node_log: NodeLog, active: Callable[[], bool]) -> None:
        self._node_log = node_log
        self._active = active
        self.malformed = 0

    def reading(
        self,
        what: str,
        decode: Callable[[object], Record],
        callback: Callable[[Record], None],
    ) -> Callable[[object], None]:
        """Return a message callback: ``callback(decode(message))`` for a ``what`` that reads."""

        def on_message(message: object) -> None:
            if not self._active():
                return
            try:
                record = decode(message)
            except MalformedMessageError as error:
                self.malformed += 1
                self._node_log.emit(
                    warning(f'ignoring a malformed {what}: {error}', f'malformed {what}')
                )
                return
            callback(record)

        return on_message
