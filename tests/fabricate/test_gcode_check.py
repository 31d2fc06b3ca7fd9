"""The strict G-code checker: hand-made programs that break one rule each, and ones that keep them all."""
from __future__ import annotations

import pytest

from fabricate.gcode_check import check_gcode, check_gcode_file
from geometry.errors import InputError

BED = (400.0, 300.0)


def _program(*body):
    return "\n".join(["G21", "G90", *body]) + "\n"


@pytest.mark.parametrize("program, message", [
    (_program("G0 X10 Y10", "M4 S500", "G1 X20 Y10 F1000", "G0 X30 Y30", "M5"), "laser on"),
    (_program("G0 X10 Y10", "M4 S500", "G1 X20 Y10 F1000"), "laser off"),
    (_program("G0 X10 Y10", "M4 S500", "G1 X500 Y10 F1000", "M5"), "outside"),
    (_program("G0 X10 Y-1", "M5"), "outside"),
    (_program("M3 S500", "G1 X20 Y10 F1000", "M5"), "unsupported M3"),
    (_program("G0 X10 Y10", "G2 X20 Y20 I5 J5", "M5"), "unsupported G2"),
    (_program("G0 X10 Y10 Z5", "M5"), "unsupported word Z"),
    (_program("G0 X10 Y10", "M4 S1500", "G1 X20 F1000", "M5"), "S1500"),
    (_program("G0 X10 Y10", "M4 S500", "G1 X20 Y10", "M5"), "feed"),
    ("G90\nG0 X10 Y10\nM5\n", "G21"),
    (_program("G0 X10 Y10 ; " + "x" * 80, "M5"), "characters"),
    (_program("G0X10Y1." + "0" * 72, "M5"), "characters sent"),   # 80 written, 80 kept: error:11
    (_program("G0 X10 Y10", "/M4 S500", "M5"), "block delete"),
    (_program("G0 X10 Y10", "M4 S800", "G1 X50 Y10 F500", "G1 X50 Y50", "G1 X10 Y50",
              "G1 X10 Y10", "M5", "G0 X20 Y20", "M4 S200", "G1 X30 Y30 F3000", "M5"), "inside the contour"),
    (_program("; op: cut", "G0 X10 Y10", "M4 S800", "G1 X50 Y10 F500", "M5", "; op: score",
              "G0 X60 Y60", "M4 S200", "G1 X70 Y70", "M5"), "score section after the cut"),
])
def test_checker_catches_each_rule(program, message):
    res = check_gcode(program, bed=BED)
    assert not res.ok
    assert any(message in m for m in res.messages(50)), res.messages()


def test_checker_accepts_multi_pass_contours_and_closed_engraved_glyphs():
    square = ["G1 X50 Y10", "G1 X50 Y50", "G1 X10 Y50", "G1 X10 Y10"]
    prog = _program("; op: engrave", "G0 X20 Y20", "M4 S200", "G1 X30 Y20 F3000", "G1 X30 Y30",
                    "G1 X20 Y30", "G1 X20 Y20", "M5", "G0 X22 Y22", "M4 S200", "G1 X28 Y28", "M5",
                    "; op: cut", "G0 X10 Y10", "M4 S800", "G1 X50 Y10 F500", *square[1:], "M5",
                    "M4 S800", *square, "M5")
    res = check_gcode(prog, bed=BED)
    assert res.ok, res.messages()


def test_check_gcode_file_raises_a_clear_error(tmp_path):
    bad = tmp_path / "bad.gcode"
    bad.write_text(_program("G0 X10 Y10", "M4 S500", "G1 X20 Y10 F1000"))
    with pytest.raises(InputError, match="laser off"):
        check_gcode_file(bad, bed=BED)
    with pytest.raises(InputError, match="not found"):
        check_gcode_file(tmp_path / "missing.gcode", bed=BED)
