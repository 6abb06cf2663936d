"""
Missed passes in the loop: the rover drives on from its belief, and both ends count.

Passes are lost in the fault-injecting link (``FaultyLink``: the check-ins it drops) or by
the satellite itself (``miss_probability``, ``pass_delay``); see docs/schedules.md.
"""

from __future__ import annotations

from common import MAPS_DIRECTORY
import numpy as np
from psomdp_core import best_sequence_for_belief
from psomdp_core.solvers.composition import compose_sequences
from psomdp_ros import conversions, topics

SMALL_MAP = str(MAPS_DIRECTORY / 'rover_4x7.yaml')
KAPPA = 3


def test_several_passes_missed_in_a_row_are_each_planned_from_the_belief(loop, tmp_path):
    link = loop.link()
    actions = loop.record(topics.ACTION)
    plans = loop.record(topics.PLAN)
    loop.make_rover(map_file=SMALL_MAP, kappa=KAPPA, policy_file=str(tmp_path / 'policy.npz'))
    loop.make_satellite(
        map_file=SMALL_MAP, kappa=KAPPA, episodes=0, remaps=link.SATELLITE_REMAPS
    )
    loop.start()
    rover, satellite = loop.rover, loop.satellite
    grid, policy = rover.runtime.grid, rover.runtime.cached.policy
    start = satellite.runtime.link.checkin.state
    link.checkins.to_drop = 3  # the next three passes are lost
    loop.step(
        4 * KAPPA,
        until=lambda: (
            satellite.runtime.link.last_applied == rover.runtime.executive.next_sequence - 1
        ),
    )
    executive = rover.runtime.executive
    assert executive.missed_passes == 3 and executive.dilatory_ticks == 0
    issued = [conversions.command_of(message).action for _, message in actions]
    # After the start's plan, each gap is the best sequence for the belief at its pass.
    assert issued[:KAPPA] == list(policy.plans[start])
    for pass_index in (1, 2, 3):
        done = issued[: pass_index * KAPPA]
        belief, _ = compose_sequences(grid.model, np.array([start]), np.array([done]))
        best = best_sequence_for_belief(grid.model, belief[0], KAPPA, policy.values)
        assert issued[pass_index * KAPPA: (pass_index + 1) * KAPPA] == list(best.actions)
        assert list(plans[pass_index][1].data) == list(best.actions)
    loop.spin_until(loop.settled, 'the check-in after the misses')
    loop.step(KAPPA)
    assert loop.in_step() and executive.lost_checkins == 3 and executive.dilatory_ticks == 0


def test_with_a_fifth_of_the_passes_missed_and_late_the_rover_reaches_the_goal(loop, tmp_path):
    episodes = 6
    diagnostics = loop.record(topics.DIAGNOSTICS)
    summaries = loop.record(topics.EPISODE_SUMMARY)
    loop.make_rover(policy_file=str(tmp_path / 'policy.npz'))
    loop.make_satellite(seed=5, episodes=episodes, miss_probability=0.2, pass_delay=1)
    loop.start()
    rover, satellite = loop.rover, loop.satellite
    while satellite.world.finished_episodes < episodes and loop.ticks < 2000:
        loop.step()
    link, executive = satellite.runtime.link, rover.runtime.executive
    assert satellite.world.finished_episodes == episodes
    loop.spin_until(lambda: len(summaries) == episodes, 'the episode summaries')
    fields = [conversions.summary_fields(message) for _, message in summaries]
    assert all(field['goal_reached'] == 1.0 for field in fields)
    assert link.missed_passes > 0 and link.late_passes > 0
    # Every published check-in is one tick late: the rover counted its pass missed at the
    # deadline, then used it; a missed pass it counted only once.
    assert executive.missed_passes == link.missed_passes + link.late_passes
    assert executive.late_passes == link.late_passes
    assert executive.dilatory_ticks == 0  # continue: not one dilatory no-op
    heard = len(diagnostics)
    rover.diagnose()
    satellite.diagnose()
    loop.spin_until(lambda: len(diagnostics) >= heard + 2, 'the diagnostics')
    values = {}
    for _, message in diagnostics[heard:]:
        for status in message.status:
            values[status.name] = {entry.key: entry.value for entry in status.values}
    counted = {name: (got['passes missed'], got['passes late']) for name, got in values.items()}
    assert counted == {
        'psomdp: /rover_planner': (str(executive.missed_passes), str(executive.late_passes)),
        'psomdp: /satellite_checkin': (str(link.missed_passes), str(link.late_passes)),
    }
    print(
        f'\n{episodes} episodes, {loop.ticks} ticks: satellite missed {link.missed_passes} and '
        f'delayed {link.late_passes} passes; the rover counted {executive.missed_passes} '
        f'missed, used {executive.late_passes} late, planned {executive.belief_plans} times '
        'from its belief, 0 dilatory ticks'
    )


def test_passes_follow_the_schedule_and_each_plan_is_its_phase(loop, tmp_path):
    schedule, ticks = [2, 3], 17
    checkins = loop.record(topics.CHECKIN)
    plans = loop.record(topics.PLAN)
    parameters = {'map_file': SMALL_MAP, 'checkin_schedule': schedule}
    rover = loop.make_rover(policy_file=str(tmp_path / 'policy.npz'), **parameters)
    loop.make_satellite(seed=2, **parameters)
    loop.start()
    loop.step(ticks)
    grid, policy = rover.runtime.grid, rover.runtime.cached.policy
    session = rover.runtime.executive.session
    reports = {}
    for _, message in checkins:
        report = conversions.checkin_of(message, grid)
        if report.rover == session:
            reports[report.index] = report
    own = [reports[index] for index in sorted(reports)]
    # Phase 0 at the rover's request, then a pass after 2, 3, 2, 3, … applied commands.
    assert [report.follows for report in own] == [-1, 1, 4, 6, 9, 11, 14, 16]
    assert [report.phase for report in own] == [0, 1, 0, 1, 0, 1, 0, 1]
    assert [list(message.data) for _, message in plans] == [
        list(policy.phase_plans[report.phase][report.state]) for report in own
    ]
    assert rover.runtime.executive.missed_passes == 0


def test_a_late_check_ins_pose_is_stamped_when_it_was_observed(loop, tmp_path):
    """It was stamped when published: ``pass_delay`` ticks late, for anyone fusing it by time."""
    delay = 2
    poses = loop.record(topics.CHECKIN_POSE)
    loop.make_rover(map_file=SMALL_MAP, kappa=KAPPA, policy_file=str(tmp_path / 'policy.npz'))
    loop.make_satellite(map_file=SMALL_MAP, kappa=KAPPA, episodes=0, pass_delay=delay)
    loop.start()
    loop.step(4 * KAPPA)
    late = [(label, message.header.stamp.sec) for label, message in poses if label > delay]
    assert len(late) >= 3
    assert all(label - stamp == delay for label, stamp in late), late
