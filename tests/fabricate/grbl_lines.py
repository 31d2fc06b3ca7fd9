"""Lines and what GRBL 1.1 really does with them, worked out by hand from its source (gnea/grbl).

- ``protocol_main_loop`` (grbl/protocol.c) builds the line buffer character by character: once a
  comment or an overflow has begun, everything to the end of the line is thrown away except that a
  ``)`` ends a ``(`` comment; otherwise ``c <= ' '`` (blanks, tabs, control characters) is thrown
  away, ``/`` is ignored ("Block delete NOT SUPPORTED. Ignore character.": the block runs), ``(``
  starts a comment that only ``)`` or the end of the line ends (never an error), ``;`` starts a
  comment to the end of the line, the character that would be the 80th kept one sets
  ``LINE_FLAG_OVERFLOW`` (``LINE_BUFFER_SIZE`` 80: ``error:11``, STATUS_OVERFLOW, and nothing of the
  line runs), ``a``-``z`` are upper-cased, anything else is kept. An empty line answers ``ok``.
- ``gc_execute_line`` (grbl/gcode.c) then wants a letter ``A``-``Z`` (else ``error:1``,
  STATUS_EXPECTED_COMMAND_LETTER) followed by what ``read_float`` (grbl/nuts_bolts.c) reads: an
  optional ``-``/``+``, then digits with at most one ``.``, at least one digit (else ``error:2``,
  STATUS_BAD_NUMBER_FORMAT), no exponent. Blanks were already gone, so ``F - 2`` is ``F-2`` (and a
  negative F is ``error:4``, STATUS_NEGATIVE_VALUE); an ``E`` is an unsupported word (``error:20``).

Each row: the raw line, what GRBL keeps of it (None: the line overflows), GRBL's answer, and the feed
GRBL holds after the line if the row is there to show how a number is read (None otherwise). The
rows start from a controller at power-on defaults and run in order.
"""
from __future__ import annotations

GRBL_LINES = [
    # comments
    ("(a whole-line comment)", "", "ok", None),
    ("; a whole-line semicolon comment", "", "ok", None),
    ("G21 ; a trailing comment", "G21", "ok", None),
    ("G21 (a ; inside parentheses ends nothing) G90", "G21G90", "ok", None),
    ("G21 ; (parentheses after a semicolon) #", "G21", "ok", None),
    ("G21 (never closed: the rest of the line is comment #", "G21", "ok", None),
    ("(never closed, alone on its line", "", "ok", None),
    ("G21 (a ( inside is not counted) G90", "G21G90", "ok", None),
    ("G21 (one) G90 (two) G94", "G21G90G94", "ok", None),
    ("G21 () G90", "G21G90", "ok", None),
    ("G21(no blanks)G90", "G21G90", "ok", None),
    ("G21 (closed) ) G90", "G21)G90", "error:1", None),   # a stray ")" is kept, and is no letter
    ("G21 ;", "G21", "ok", None),
    # block delete, blanks, control characters, lower case
    ("/G21", "G21", "ok", None),
    ("G21 / G90", "G21G90", "ok", None),
    ("g21 g90", "G21G90", "ok", None),
    ("\tG21\tG90\t", "G21G90", "ok", None),
    ("G21\x01G90", "G21G90", "ok", None),
    ("", "", "ok", None),
    ("   ", "", "ok", None),
    ("%", "%", "error:1", None),
    # numbers: blanks inside them, signs, decimal points
    ("f 6 0 0", "F600", "ok", 600.0),
    ("F 1 2 . 5", "F12.5", "ok", 12.5),
    ("F60 0", "F600", "ok", 600.0),
    ("F+.5", "F+.5", "ok", 0.5),
    ("F3.", "F3.", "ok", 3.0),
    ("F - 2", "F-2", "error:4", 3.0),
    ("F.", "F.", "error:2", 3.0),
    ("F", "F", "error:2", 3.0),
    ("F--1", "F--1", "error:2", 3.0),
    ("F1.2.3", "F1.2.3", "error:1", 3.0),
    ("F1E3", "F1E3", "error:20", 3.0),
    # line length: 79 kept characters fit, 80 overflow; comments and blanks do not count
    ("F1." + "0" * 76, "F1." + "0" * 76, "ok", 1.0),
    ("F2." + "0" * 77, None, "error:11", 1.0),
    ("F3." + "0" * 76 + " (a comment takes no room in the line buffer)", "F3." + "0" * 76, "ok", 3.0),
    ("F 4 . " + "0 " * 40 + "0" * 36, "F4." + "0" * 76, "ok", 4.0),
]
# (Every raw row fits GRBL's 128-byte serial buffer with its line end: the emulator holds a line's raw
# bytes until its end arrives, where a real GRBL with an idle parser moves them on as they come.)
assert all(len(raw) + 1 <= 128 for raw, *_ in GRBL_LINES)
