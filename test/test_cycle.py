"""The control cycle's write half (core.cycle, no ROS): the delay line keyed by sample, what acts
when an answer is late, the interlock between the command and the valve."""

import math

from ehcascade_ros.core.cycle import CommandPath, interlocked
from ehcascade_ros.core.interlock import Interlock, InterlockParams


def taken(path, ticks):
    """take() at each tick, with what has come by tick + 1 (T = 1 s, t0 = 0): the instant the
    period from the tick is simulated."""
    return [path.take(k, now=k + 1.0) for k in ticks]


def test_an_answer_there_by_its_tick_acts_and_a_late_one_gives_way_to_the_newest_that_came():
    """d = 1: the answer to sample k acts from tick k + 1 if it came by then; a late one is
    counted and the newest earlier answer that had come acts, else the command acting (held);
    an answer superseded by a newer one never acts afterwards."""
    path = CommandPath(delay=1, period=1.0)
    came = {0: 2.0, 1: 5.0, 2: 5.1, 3: 5.2, 4: 5.3, 5: 9.0}
    out = []
    for k in range(7):                      # cycle k: its answer, then the tick's write
        if k in came:
            path.offer(k, float(k + 1), came=came[k])
        out.append(path.take(k, now=k + 1.0))
    assert out == [(0.0, True), (1.0, True), (1.0, False), (1.0, False), (2.0, False),
                   (5.0, True), (5.0, False)]
    assert path.late_commands == 4
    # the superseded answers (samples 2, 3) are gone; a repeat or an old sample is refused
    assert not path.has(2) and not path.has(3)
    assert not path.offer(3, 99.0) and not path.offer(4, 99.0)


def test_with_no_delay_a_late_answer_leaves_the_command_acting():
    path = CommandPath(delay=0, period=1.0)
    path.offer(0, 7.0, came=0.5)
    assert path.take(0, now=1.0) == (7.0, True)
    path.offer(1, 8.0, came=2.5)
    assert path.take(1, now=2.0) == (7.0, False)
    assert path.take(2, now=3.0) == (8.0, False)    # it came by then: the newest that came acts


def test_ticks_without_an_answer_carry_the_command_along_its_rate_for_the_ramp_then_hold():
    """Ramp of 2 periods at the rate the answer came with (0.25 A/s, then -1 A/s for the next):
    eq (H) carried on one period at a time, then held; a late answer that comes restarts it."""
    path = CommandPath(delay=1, period=1.0, ramp_periods=2)
    path.offer(0, 1.0, rate=0.25, came=0.5)
    got = taken(path, range(1, 5))                  # samples 1-3 never answered
    path.offer(4, 3.0, rate=-1.0, came=6.5)         # late: after tick 5's instant (6 s)
    got += taken(path, range(5, 10))
    assert [c for c, _ in got] == [1.0, 1.25, 1.5, 1.5, 1.5, 3.0, 2.0, 1.0, 1.0]
    assert [ok for _, ok in got] == [True] + [False] * 8
    # a trip stops the carrying on: 0 A until a new answer acts
    path.stop_holding()
    assert path.take(10, now=11.0) == (0.0, False)


def test_the_interlock_stands_between_the_command_and_the_valve():
    """A non-finite command trips before it reaches the valve; a failing sample check trips; a
    tripped interlock gives 0 A whatever the command, and runs no check."""
    il = Interlock(InterlockParams())
    assert interlocked(il, 0.01, lambda: None) == (0.01, None)
    valve, reason = interlocked(il, math.nan, lambda: None)
    assert valve == 0.0 and 'non-finite' in reason
    valve, reason = interlocked(il, 0.01, lambda: 'position 0.06 m outside')
    assert (valve, reason) == (0.0, 'position 0.06 m outside')
    il.trip('emergency stop', 0.0)

    def never():
        raise AssertionError('a tripped interlock checks nothing')
    assert interlocked(il, 0.02, never) == (0.0, None)
