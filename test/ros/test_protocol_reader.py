"""Protocol messages read for a node's callbacks: records while active, malformed ones counted."""

from __future__ import annotations

from psomdp_core.execution.checkin_protocol import Command
from psomdp_ros import conversions
from psomdp_ros.log_lines import NodeLog
from psomdp_ros.protocol_reader import ProtocolReader
from std_msgs.msg import Int64MultiArray


class Warnings:
    """The texts a node log emits at WARNING."""

    def __init__(self):
        self.logged = []

    def warning(self, text):
        self.logged.append(text)


def test_a_command_is_read_while_active_and_a_malformed_one_is_counted_and_warned_of():
    warnings, commands, active = Warnings(), [], [True]
    reader = ProtocolReader(NodeLog(warnings, lambda: 5.0), lambda: active[0])
    on_message = reader.reading('command', conversions.command_of, commands.append)
    command = Command(rover=7, sequence=3, action=1)
    on_message(conversions.command_message(command))
    assert commands == [command]
    on_message(Int64MultiArray(data=[7, 3]))  # one field short, no layout
    on_message(Int64MultiArray(data=[7, 3]))
    assert commands == [command] and reader.malformed == 2
    assert len(warnings.logged) == 1  # the second within the throttle
    assert warnings.logged[0].startswith('ignoring a malformed command: ')
    active[0] = False
    on_message(conversions.command_message(command))
    on_message(Int64MultiArray(data=[7, 3]))
    assert commands == [command] and reader.malformed == 2  # inactive: nothing is read
