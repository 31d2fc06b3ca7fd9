"""The one G-code reader: words, the modal state, and its four users agreeing on a program."""
from __future__ import annotations

import numpy as np
import pytest

from fabricate.cutting import read_gcode, resume_preamble
from fabricate.drivers.grbl import clean_line
from fabricate.gcode_check import check_gcode
from fabricate.gcode_reader import (GcodeReader, estimated_seconds, has_axes, parse_line, parse_moves, sendable,
                                    waits_for_planner)
from rig.cutting_job import line_times
from rig.pictures import gcode_paths
from sim.grbl_emulator import _strip_line
from tests.fabricate.grbl_lines import GRBL_LINES


def test_a_line_is_read_as_grbl_reads_it():
    assert parse_line("g1 x 10.5 Y-2 (a note) f.5 ; the rest") == (
        [("G", 1.0), ("X", 10.5), ("Y", -2.0), ("F", 0.5)], None)
    assert parse_line("   ; only a comment") == ([], None)
    words, error = parse_line("G1 X10 #5")
    assert words == [("G", 1.0), ("X", 10.0)] and error == "cannot read '#5'"


#: Every comment form GRBL 1.1 accepts (grbl/protocol.c: "(" ignores all characters until ")" or the end
#: of the line, ";" ignores the rest of the line, blanks are thrown away, letters upper-cased), each line
#: with what GRBL keeps of it, written out by hand.
COMMENT_FORMS = [
    ("; a whole-line semicolon comment", ""),
    ("(a whole-line comment in parentheses)", ""),
    ("; estimated_s: 12.5", ""),
    ("G21 G90 ; a comment after the words", "G21G90"),
    ("G0 X1 (between words) Y2", "G0X1Y2"),
    ("G0(no blanks around it)X3Y4", "G0X3Y4"),
    ("G1 X5 (one) Y6 (two) F600", "G1X5Y6F600"),
    ("G1 X7 (a ; inside parentheses ends nothing) Y8", "G1X7Y8"),
    ("G1 X9 ; (parentheses after a semicolon) Y99", "G1X9"),
    ("G1 Y10 (never closed: GRBL drops the rest of the line Y99", "G1Y10"),
    ("G1 X11 () Y12", "G1X11Y12"),
    ("(a ( inside and a ; too)", ""),
    ("m4 s500 (lower case words)", "M4S500"),
    ("\tG1 X 13\tY14 ;tabs, and a blank between a letter and its number", "G1X13Y14"),
    ("   ", ""),
    ("", ""),
    ("M5 ;", "M5"),
]


def test_read_gcode_and_the_reader_agree_on_every_comment_form(tmp_path):
    path = tmp_path / "comments.gcode"
    path.write_text("\n".join(raw for raw, _ in COMMENT_FORMS) + "\n")
    job = read_gcode(path)
    expected = [(n, kept) for n, (_, kept) in enumerate(COMMENT_FORMS, start=1) if kept]
    assert job["lines"] == expected  # file line numbers, and the text GRBL keeps of each line
    assert job["estimated_s"] == 12.5
    for n, (raw, kept) in enumerate(COMMENT_FORMS, start=1):
        assert sendable(raw) == kept == clean_line(raw), raw  # the driver's cleaning agrees too
        words, error = parse_line(raw)
        assert error is None, raw
        assert words == parse_line(kept)[0], raw  # the same words, read raw or as sent
        assert bool(words) == bool(kept), raw
    # the reader follows the file as written and as sent to the same place, in the same modal state
    raw_reader, sent_reader = GcodeReader(), GcodeReader()
    list(raw_reader.blocks(path.read_text()))
    list(sent_reader.blocks(job["lines"]))
    assert raw_reader.state == sent_reader.state
    assert raw_reader.state.position == [13.0, 14.0, 0.0] and raw_reader.state.spindle == 5


def test_the_reader_and_the_driver_keep_of_a_line_what_grbl_keeps():
    """GRBL 1.1's own answers (tests/fabricate/grbl_lines.py, from protocol.c, gcode.c, nuts_bolts.c):
    what is sent is what GRBL keeps, a line GRBL cannot read (error:1, error:2) is one the reader
    cannot read, and a number with blanks inside is read as GRBL reads it."""
    for raw, kept, answer, feed in GRBL_LINES:
        sent = sendable(raw)
        assert clean_line(raw) == sent, raw  # the driver sends what the reader says is sent
        if kept is None:
            assert len(sent) >= 80, raw  # GRBL's overflow: the callers refuse such a line by its length
        else:
            assert sent == kept, raw
        words, error = parse_line(raw)
        assert (error is not None) == (answer in ("error:1", "error:2")), (raw, error)
        assert words == parse_line(sent)[0], raw
        if feed is not None and answer == "ok":
            assert dict(words)["F"] == feed, raw


def test_what_is_sent_of_a_line_agrees_with_the_emulators_firmware_loop_on_random_lines():
    """Two ways of reading a line, one a regular expression, one the emulator's character-by-character
    copy of protocol.c's loop, on random lines of comment characters, blanks, "/", lower case."""
    rng = np.random.default_rng(25)
    alphabet = np.array(list("GXYFgxm0129.-+ \t\x01();;((//)%"))
    for _ in range(5000):
        raw = "".join(rng.choice(alphabet, rng.integers(0, 90)))
        kept, overflow = _strip_line(raw)
        sent = sendable(raw)
        if overflow:
            assert len(sent) >= 80 and sent.startswith(kept), raw
        else:
            assert sent == kept, raw


def test_the_estimate_header_is_read_from_a_comment_line_only():
    assert estimated_seconds("; estimated_s: 42.0") == 42.0
    assert estimated_seconds("  ;estimated_s:1e2") == 100.0
    assert estimated_seconds("; estimated_s: 1.2.3") is None  # not a number
    assert estimated_seconds("G1 X1 ; estimated_s: 5") is None  # a header, not a trailing comment
    assert estimated_seconds("; job: estimated_s: 5") is None


def test_the_planner_waits_for_laser_changes_program_ends_and_dwells_only():
    for line in ("M3S100", "M4", "M05", "M30", "M2", "G4P0.5", "G04 P1"):
        assert waits_for_planner(parse_line(line)[0]), line
    for line in ("G1X5", "S200", "M8", "G40", "F600"):
        assert not waits_for_planner(parse_line(line)[0]), line
    assert has_axes(parse_line("G0 Z5")[0]) and not has_axes(parse_line("G4 P2")[0])


def test_the_modal_state_follows_units_distance_mode_laser_and_program_end():
    reader = GcodeReader()
    s = reader.state
    assert (s.motion, s.mm, s.absolute, s.spindle, s.feed) == (None, True, True, 5, None)  # GRBL's defaults
    blocks = list(reader.blocks("G0 X10 Y10\nG91 G1 X5 F600\nG20 Y1\nM4 S300\nG4 P0.25\nM2\n"))
    assert blocks[1].start == (10.0, 10.0, 0.0)
    assert s.position == pytest.approx([15.0, 35.4, 0.0])  # the G20 line's Y is relative inches
    assert (s.motion, s.mm, s.feed, s.feed_mm_min, s.power) == (1, False, 600.0, 600.0 * 25.4, 300.0)
    assert blocks[4].dwell == 0.25 and blocks[3].dwell is None
    assert s.absolute and s.spindle == 5 and not s.laser_on  # M2 ended the program


PROGRAM = ["G21 G90", "G0 X10 Y10", "M4 S500", "G91", "G1 X5 F600", "G1 Y5", "G90", "G1 X10 Y10", "M5",
           "G0 X0 Y0"]


def test_pictures_time_bounds_and_resume_agree_on_where_the_machine_is():
    lines = list(enumerate(PROGRAM, start=1))
    segments = gcode_paths("\n".join(PROGRAM))
    # the relative moves are drawn where they go, and burn
    assert [s[:4] for s in segments] == [(0, 0, 10, 10), (10, 10, 15, 10), (15, 10, 15, 15), (15, 15, 10, 10),
                                         (10, 10, 0, 0)]
    assert [s[4] for s in segments] == [False, True, True, True, False]
    times = line_times(lines)
    assert set(times) == {2, 5, 6, 8, 10}
    assert times[5] == pytest.approx(times[6])  # both 5 mm at 600 mm/min
    for n, (x0, y0, x1, y1, _) in zip((2, 5, 6, 8, 10), segments):
        # resuming at each motion line starts from the point the picture draws it from
        assert resume_preamble(lines, n)[2] == f"G0X{x0:.3f}Y{y0:.3f}"
    assert resume_preamble(lines, 6)[3:] == ["G91", "F600S500", "M4"]


def test_the_checker_and_the_estimate_read_the_same_moves():
    text = "\n".join(["G21", "G90", "G0 X10 Y10", "; op: cut", "M4 S500", "G1 X20 Y10 F1000", "G1 X20 Y20",
                      "M5", "G0 X0 Y0"]) + "\n"
    res = check_gcode(text, bed=(100.0, 100.0))
    assert res.ok, res.messages()
    mv = parse_moves(text)
    assert res.moves == len(mv["points"]) == 4
    assert res.bounds == (0.0, 0.0, 20.0, 20.0)
    assert mv["op"] == ["", "cut", "cut", "cut"] and mv["line"].tolist() == [3, 6, 7, 9]


def test_parse_moves_marks_synchronisations():
    mv = parse_moves("\n".join(["G21", "G90", "G0 X10 Y10", "M4 S500", "G1 X20 Y10 F1000", "G1 X30", "M5",
                                 "G0 X0 Y0"]))
    assert mv["rapid"].tolist() == [True, False, False, True]
    assert mv["sync"].tolist() == [False, True, False, True]
    assert mv["laser"].tolist() == [False, True, True, False]
