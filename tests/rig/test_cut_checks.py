"""`rig cut` checks the G-code before anything moves; the station file's Modbus map is validated."""
from __future__ import annotations

import pytest

from rig.cli import main
from rig.config import DEFAULT_PATH, load_config


def _job(path, x_end):
    path.write_text("; estimated_s: 1\nG21 G90\nM5\nG0 X1 Y1\nM4 S300\nF1200\n"
                    f"G1 X{x_end} Y1\nM5\n")
    return path


def test_out_of_bed_gcode_is_refused_before_streaming(tmp_path, capsys):
    bad = _job(tmp_path / "wide.gcode", 700)
    assert main(["cut", str(bad), "--sim", "--bed", "600x400"]) == 3
    err = capsys.readouterr().err
    assert "wide.gcode" in err and "G-code fails the checks" in err
    assert not (tmp_path / "wide.cut.json").exists(), "nothing was streamed, so no stream log"


def test_in_bed_gcode_streams(tmp_path, capsys):
    good = _job(tmp_path / "ok.gcode", 50)
    assert main(["cut", str(good), "--sim", "--bed", "600x400", "--json"]) == 0
    assert (tmp_path / "ok.cut.json").is_file()


def _station_file(tmp_path, io_map_lines):
    text = DEFAULT_PATH.read_text()
    start = text.index("[io_map]")
    end = text.index("[calibration]")
    path = tmp_path / "station.toml"
    path.write_text(text[:start] + "[io_map]\n" + io_map_lines + "\n" + text[end:])
    return path


def test_io_map_overrides_the_default_addresses(tmp_path):
    config = load_config(_station_file(tmp_path, "lid_closed = 7\nexhaust = 5"))
    assert config.io_map == {"lid_closed": 7, "exhaust": 5}
    from fabricate.drivers.modbus_io import RegisterMap

    register_map = RegisterMap.from_mapping(config.io_map)
    assert (register_map.lid_closed, register_map.exhaust, register_map.laser_enable) == (7, 5, 0)


@pytest.mark.parametrize("lines, words", [("lid_open = 3", "lid_open"), ("exhaust = -1", "exhaust")])
def test_bad_io_map_is_a_clear_error(tmp_path, lines, words):
    from geometry.errors import InputError

    with pytest.raises(InputError) as err:
        load_config(_station_file(tmp_path, lines))
    assert words in str(err.value) and "station.toml" in str(err.value)
