"""Where an interrupted cut resumes, against hand-worked G-code."""
from __future__ import annotations

from rig.cutting_job import drain_wait, line_times, resume_point

PROGRAM = [(1, "G21"), (2, "G90"), (3, "M5"), (4, "G0X10Y0"), (5, "M4S250"), (6, "G1X20Y0F600"),
           (7, "G1X20Y10"), (8, "G1X10Y10"), (9, "G1X10Y0"), (10, "M5"), (11, "G0X50Y50"),
           (12, "M4S250"), (13, "G1X60Y50F600"), (14, "S200"), (15, "G1X60Y60"), (16, "G1X50Y60"),
           (17, "M5")]


def test_after_a_crash_the_in_flight_line_is_resent():
    row = {"last_sent": 15, "last_acked": 13}
    start, why = resume_point(row, PROGRAM, kept_running=True)
    assert start == 15 and "line 15 was in flight" in why and "no line is skipped" in why


def test_nothing_sent_starts_at_the_beginning():
    assert resume_point({"last_sent": 0, "last_acked": 0}, PROGRAM, kept_running=True)[0] == 0


def test_after_a_hold_it_goes_back_past_the_planner_but_not_past_a_laser_change():
    # line 12 (M4) made GRBL empty its planner: everything before it ran
    assert resume_point({"last_sent": 16, "last_acked": 15}, PROGRAM, kept_running=False)[0] == 13
    # a 2-block planner: lines 9 and 8 queued, 7 moving: resume from 7
    assert resume_point({"last_sent": 9, "last_acked": 9}, PROGRAM, kept_running=False, blocks=2)[0] == 7


def test_line_times_and_drain_wait():
    times = line_times(PROGRAM, accel=1000.0)
    # 10 mm at 600 mm/min = 10 mm/s: 1 s cruise plus 0.01 s lost to acceleration and deceleration
    assert abs(times[6] - 1.01) < 1e-9
    assert abs(times[4] - 0.2) < 1e-9  # a 10 mm rapid at 6000 mm/min: a triangle profile, 2 x 0.1 s
    row = {"last_sent": 9, "last_acked": 7, "at": 1000.0}
    wait = drain_wait(row, PROGRAM, now=1000.0)
    assert abs(wait - (times[4] + times[6] + times[7] + times[8] + times[9] + 0.5)) < 1e-9
    assert drain_wait(row, PROGRAM, now=2000.0) == 0.0
