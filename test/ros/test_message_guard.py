"""The guard of a node's subscription callbacks: what a message raises is counted, not fatal."""

from __future__ import annotations

from psomdp_ros.message_guard import GuardedCallback, LOG_SECONDS, MessageGuard


class Warnings:
    """The warnings a guard logs, with the keyword arguments it logs them with."""

    def __init__(self):
        self.logged = []

    def __call__(self, text, **keywords):
        self.logged.append((text, keywords))


def test_an_exception_from_a_message_is_one_throttled_warning_and_a_count():
    warnings, handled = Warnings(), []

    def on_message(message):
        if message is None:
            raise OverflowError('cannot convert float infinity to integer')
        handled.append(message)

    guard = MessageGuard(warnings)
    callback = guard.wrap('goal_pose', on_message)
    assert isinstance(callback, GuardedCallback) and callback.callback is on_message
    for message in ('first', None, None, 'last'):
        callback(message)  # never raises
    assert handled == ['first', 'last']
    assert guard.refused == {'goal_pose': 2}
    assert guard.diagnostic_values() == {'messages refused: goal_pose': 2}
    text, keywords = warnings.logged[-1]
    assert text == (
        'refused a message on goal_pose: OverflowError: cannot convert float infinity to '
        'integer (2 refused on it so far)'
    )
    assert keywords == {'throttle_duration_sec': LOG_SECONDS}


def test_the_guard_counts_per_topic():
    guard = MessageGuard(Warnings())

    def broken(message):
        raise MemoryError()

    for topic in ('map', 'map', 'rover/action'):
        guard.wrap(topic, broken)(object())
    assert guard.diagnostic_values() == {
        'messages refused: map': 2,
        'messages refused: rover/action': 1,
    }
