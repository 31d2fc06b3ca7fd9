"""Station configuration: the default loads; every kind of mistake names the key and the file."""
from __future__ import annotations

import tomllib

import pytest

from geometry.errors import InputError
from rig.config import DEFAULT_PATH, SIM, load_config

DEFAULT_TEXT = DEFAULT_PATH.read_text()


def write(tmp_path, text):
    path = tmp_path / "station.toml"
    path.write_text(text)
    return path


def test_default_loads_and_sim_swaps_every_device():
    config = load_config(DEFAULT_PATH)
    assert config.devices.grbl_port == "/dev/ttyUSB0" and not config.devices.simulated
    assert config.sheet().size == "600x400" and config.material() == "card"
    sim = load_config(DEFAULT_PATH, sim=True).devices
    assert (sim.camera, sim.projector_display, sim.grbl_port, sim.modbus_host) == (SIM,) * 4
    assert sim.simulated


def test_relative_paths_are_relative_to_the_file(tmp_path):
    config = load_config(write(tmp_path, DEFAULT_TEXT))
    assert config.jobs_root == tmp_path.resolve() / "jobs"
    assert config.calibration_file == tmp_path.resolve() / "calibration.json"


@pytest.mark.parametrize("section,key", [
    (section, key) for section, table in tomllib.loads(DEFAULT_TEXT).items()
    if section not in ("sheets", "materials", "io_map") for key in table if key != "modbus_device_id"])
def test_each_missing_key_is_named(tmp_path, section, key):
    lines = DEFAULT_TEXT.splitlines()
    current, kept = None, []
    for line in lines:
        if line.startswith("["):
            current = line.strip("[] ").split("]")[0]
        if current == section and line.split("=")[0].strip() == key:
            continue
        kept.append(line)
    path = write(tmp_path, "\n".join(kept))
    with pytest.raises(InputError) as err:
        load_config(path)
    assert f"missing key '{section}.{key}'" in str(err.value)
    assert str(path) in str(err.value)


def test_optional_key_has_its_default(tmp_path):
    config = load_config(write(tmp_path, DEFAULT_TEXT.replace("modbus_device_id = 1", "")))
    assert config.devices.modbus_device_id == 1


def test_io_map_is_optional(tmp_path):
    start, end = DEFAULT_TEXT.index("[io_map]"), DEFAULT_TEXT.index("[calibration]")
    config = load_config(write(tmp_path, DEFAULT_TEXT[:start] + DEFAULT_TEXT[end:]))
    assert config.io_map == {}


@pytest.mark.parametrize("old,new,message", [
    ('grbl_port = "/dev/ttyUSB0"', 'gbrl_port = "/dev/ttyUSB0"', "unknown key 'devices.gbrl_port'"),
    ("views = 8", 'views = "eight"', "key 'job.views' must be an integer, not str"),
    ("views = 8", "views = 0", "key 'job.views' must be 1..72"),
    ("width = 600.0", "width = -1", "key 'sheets.bed.width' must be positive"),
    ('sheet = "bed"', 'sheet = "table"', "key 'job.sheet' names sheet 'table'"),
    ('material = "card"', 'material = "gold"', "key 'job.material' names 'gold'"),
    ("[calibration]", "[calibrashun]", "unknown key 'calibrashun'"),
])
def test_wrong_keys_are_named(tmp_path, old, new, message):
    assert old in DEFAULT_TEXT
    path = write(tmp_path, DEFAULT_TEXT.replace(old, new, 1))
    with pytest.raises(InputError) as err:
        load_config(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_typo_gets_a_suggestion(tmp_path):
    path = write(tmp_path, DEFAULT_TEXT.replace("grbl_port =", "gbrl_port ="))
    with pytest.raises(InputError) as err:
        load_config(path)
    assert err.value.hint == "did you mean 'devices.grbl_port'?"


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(InputError, match="not valid TOML"):
        load_config(write(tmp_path, "[station\nname ="))


def test_env_variable_picks_the_file(tmp_path, monkeypatch):
    path = write(tmp_path, DEFAULT_TEXT.replace('name = "leafweave-1"', 'name = "bench-2"'))
    monkeypatch.setenv("LEAFWEAVE_CONFIG", str(path))
    assert load_config().name == "bench-2"
