"""The log a node emits its lines through: each at its level, repeats of a kind throttled."""

from __future__ import annotations

from psomdp_ros.log_lines import error, info, NodeLog, Severity, warning


class Logger:
    """The lines a node log emits, as (method name, text) pairs."""

    def __init__(self):
        self.logged = []

    def __getattr__(self, method):
        return lambda text: self.logged.append((method, text))


class Clock:
    """Wall seconds that a test sets."""

    def __init__(self):
        self.seconds = 100.0

    def __call__(self):
        return self.seconds


def test_each_line_is_emitted_at_its_level():
    logger = Logger()
    NodeLog(logger, lambda: 5.0).emit(info('a'), warning('b'), error('c'))
    assert logger.logged == [('info', 'a'), ('warning', 'b'), ('error', 'c')]
    assert [line.severity for line in (info('a'), warning('b'), error('c'))] == list(Severity)


def test_repeats_of_a_kind_are_dropped_for_the_throttle_and_other_kinds_are_not():
    logger, clock = Logger(), Clock()
    log = NodeLog(logger, lambda: 5.0, clock)
    log.emit(warning('missed 1', 'missed'), warning('dropped 1', 'dropped'))
    clock.seconds += 4.9
    log.emit(warning('missed 2', 'missed'), info('untyped 1'), info('untyped 2'))
    clock.seconds += 0.1
    log.emit(warning('missed 3', 'missed'), warning('dropped 2', 'dropped'))
    texts = [text for _, text in logger.logged]
    assert texts == ['missed 1', 'dropped 1', 'untyped 1', 'untyped 2', 'missed 3', 'dropped 2']


def test_a_new_throttle_takes_effect_at_once():
    logger, clock, throttle = Logger(), Clock(), [5.0]
    log = NodeLog(logger, lambda: throttle[0], clock)
    log.emit(warning('first', 'kind'))
    throttle[0] = 0.0
    log.emit(warning('second', 'kind'))
    assert [text for _, text in logger.logged] == ['first', 'second']


def test_lines_of_every_level_go_through_one_rclpy_logger():
    from rclpy.logging import get_logger

    log = NodeLog(get_logger('node_log_test'), lambda: 5.0)
    for _ in range(2):  # rclpy refuses a call site whose severity changes between calls
        log.emit(info('a'), warning('b'), error('c'), info('d'))
