"""
The lines a node logs, chosen without ROS, and the log that emits them, throttled by kind.

The choice of what a node says about an event — which level, which text — is made by plain
functions (:mod:`psomdp_ros.rover_log`, :mod:`psomdp_ros.satellite_log`) that return
:class:`LogLine` values; the node hands them to its :class:`NodeLog`. A line with a ``kind``
is a warning (or note) that may repeat: the log emits at most one line of each kind per
``log_throttle`` wall seconds and drops the repeats in between.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import time
from typing import Callable, Dict, Optional


class Severity(enum.Enum):
    """The level of a log line, named as the logger's method that emits it."""

    INFO = 'info'
    WARNING = 'warning'
    ERROR = 'error'


@dataclass(frozen=True)
class LogLine:
    """One line to log; lines of the same ``kind`` are throttled together (None: never)."""

    severity: Severity
    text: str
    kind: Optional[str] = None


def info(text: str, kind: Optional[str] = None) -> LogLine:
    """Return an INFO line of ``text``, throttled by ``kind`` if one is given."""
    return LogLine(Severity.INFO, text, kind)


def warning(text: str, kind: Optional[str] = None) -> LogLine:
    """Return a WARNING line of ``text``, throttled by ``kind`` if one is given."""
    return LogLine(Severity.WARNING, text, kind)


def error(text: str) -> LogLine:
    """Return an ERROR line of ``text`` (errors are never throttled)."""
    return LogLine(Severity.ERROR, text)


class NodeLog:
    """
    Emits log lines to ``logger`` (anything with info, warning and error methods).

    ``throttle_seconds`` returns the current throttle (a live parameter); ``clock`` returns
    wall seconds.
    """

    def __init__(
        self,
        logger,
        throttle_seconds: Callable[[], float],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._logger = logger
        self._throttle_seconds = throttle_seconds
        self._clock = clock
        self._last_emitted: Dict[str, float] = {}

    def emit(self, *lines: LogLine) -> None:
        """
        Log each of ``lines`` at its level, unless its kind was logged too recently.

        Each level is logged from a call site of its own: rclpy refuses a call site whose
        severity changes between calls.
        """
        for line in lines:
            if line.kind is not None and self._throttled(line.kind):
                continue
            if line.severity is Severity.INFO:
                self._logger.info(line.text)
            elif line.severity is Severity.WARNING:
                self._logger.warning(line.text)
            else:
                self._logger.error(line.text)

    def _throttled(self, kind: str) -> bool:
        now, last = self._clock(), self._last_emitted.get(kind)
        if last is not None and now - last < self._throttle_seconds():
            return True
        self._last_emitted[kind] = now
        return False
