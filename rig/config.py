"""Station configuration in TOML: devices, calibration, sheet and material presets, job defaults.

Where it comes from, first match wins: ``--config FILE``, the ``LEAFWEAVE_CONFIG`` environment
variable, ``./station.toml``, the packaged default ``rig/station_default.toml``.

Every key of the schema below is checked: a missing key, an unknown key (a typo) or a value of the
wrong type is an :class:`~geometry.errors.InputError` naming the key and the file. ``--sim`` swaps
every device for its simulator (:meth:`StationConfig.simulated`), so the same file serves the real
station and the simulated one.
"""
from __future__ import annotations

import dataclasses
import difflib
import os
import tomllib
from pathlib import Path

from geometry.errors import InputError

DEFAULT_PATH = Path(__file__).with_name("station_default.toml")
SIM = "sim"  # the device URL that stands for "the simulator"

_REQUIRED = object()

# section -> key -> (type, default or _REQUIRED, check or None)
_POSITIVE = (lambda v: v > 0, "must be positive")
_NONNEG = (lambda v: v >= 0, "must not be negative")
_SCHEMA = {
    "station": {"name": (str, _REQUIRED, None), "jobs": (str, _REQUIRED, None)},
    "devices": {
        "camera": (str, _REQUIRED, None),
        "projector_display": (int, _REQUIRED, _NONNEG),
        "grbl_port": (str, _REQUIRED, None),
        "modbus_host": (str, _REQUIRED, None),
        "modbus_device_id": (int, 1, (lambda v: 0 <= v <= 247, "must be 0..247")),
    },
    "calibration": {"file": (str, _REQUIRED, None)},
    "job": {
        "views": (int, _REQUIRED, (lambda v: 1 <= v <= 72, "must be 1..72")),
        "strips": (int, _REQUIRED, _POSITIVE),
        "strips_v": (int, _REQUIRED, _POSITIVE),
        "size_mm": (float, _REQUIRED, _POSITIVE),
        "target_vertices": (int, _REQUIRED, (lambda v: v >= 100, "must be at least 100")),
        "sheet": (str, _REQUIRED, None),
        "material": (str, _REQUIRED, None),
    },
}
_SHEET_SCHEMA = {"width": (float, _REQUIRED, _POSITIVE), "height": (float, _REQUIRED, _POSITIVE),
                 "margin": (float, _REQUIRED, _NONNEG), "spacing": (float, _REQUIRED, _NONNEG)}
_MATERIAL_SCHEMA = {"preset": (str, _REQUIRED, None)}


@dataclasses.dataclass(frozen=True)
class Devices:
    """Where the station's devices are; ``"sim"`` stands for a simulator."""

    camera: str
    projector_display: int | str
    grbl_port: str
    modbus_host: str
    modbus_device_id: int = 1

    @property
    def simulated(self) -> bool:
        return self.grbl_port == SIM


@dataclasses.dataclass(frozen=True)
class Sheet:
    name: str
    width: float
    height: float
    margin: float
    spacing: float

    @property
    def size(self) -> str:
        """The ``WxH`` text the layout stage takes."""
        return f"{self.width:g}x{self.height:g}"


@dataclasses.dataclass(frozen=True)
class StationConfig:
    """A checked station configuration."""

    path: Path
    name: str
    jobs_root: Path
    devices: Devices
    calibration_file: Path
    job: dict
    sheets: dict
    materials: dict
    io_map: dict = dataclasses.field(default_factory=dict)  # Modbus addresses overriding the default map

    def simulated(self) -> "StationConfig":
        """The same configuration with every device swapped for its simulator."""
        devices = Devices(camera=SIM, projector_display=SIM, grbl_port=SIM, modbus_host=SIM,
                          modbus_device_id=self.devices.modbus_device_id)
        return dataclasses.replace(self, devices=devices)

    def sheet(self, name: str | None = None) -> Sheet:
        name = name or self.job["sheet"]
        if name not in self.sheets:
            raise InputError(f"no sheet preset {name!r}", path=self.path,
                             hint="presets: " + ", ".join(sorted(self.sheets)))
        return self.sheets[name]

    def material(self, name: str | None = None) -> str:
        """The laser preset name of material ``name`` (the job's default when None)."""
        name = name or self.job["material"]
        if name not in self.materials:
            raise InputError(f"no material preset {name!r}", path=self.path,
                             hint="presets: " + ", ".join(sorted(self.materials)))
        return self.materials[name]


def find_config_path(path=None) -> Path:
    """The configuration file to use (see the module docstring for the order)."""
    if path is not None:
        return Path(path)
    env = os.environ.get("LEAFWEAVE_CONFIG")
    if env:
        return Path(env)
    local = Path("station.toml")
    return local if local.is_file() else DEFAULT_PATH


def load_config(path=None, *, sim: bool = False) -> StationConfig:
    """Read, check and return the station configuration.

    Parameters
    ----------
    path : str or os.PathLike, optional
        The TOML file; None picks one as the module docstring says.
    sim : bool
        Swap every device for its simulator.

    Raises
    ------
    InputError
        The file is missing or not TOML, or a key is missing, unknown or of the wrong type (the
        message names the key and the file).
    """
    path = find_config_path(path)
    try:
        raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("station configuration not found", path=path,
                         hint=f"copy {DEFAULT_PATH} and edit it, or leave --config out") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the station configuration: {exc}", path=path) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", path=path) from None
    config = parse_config(raw, path)
    return config.simulated() if sim else config


def parse_config(raw: dict, path) -> StationConfig:
    """Check the parsed TOML ``raw`` (read from ``path``) and build the configuration."""
    path = Path(path)
    base = Path.cwd() if path.resolve() == DEFAULT_PATH.resolve() else path.resolve().parent
    known = set(_SCHEMA) | {"sheets", "materials", "io_map"}
    _no_unknown(raw, known, "", path)
    values = {section: _section(raw, section, keys, path) for section, keys in _SCHEMA.items()}
    sheets = {name: Sheet(name, **_section(raw["sheets"], name, _SHEET_SCHEMA, path, prefix="sheets."))
              for name in _table(raw, "sheets", path)}
    materials = {name: _section(raw["materials"], name, _MATERIAL_SCHEMA, path,
                                prefix="materials.")["preset"]
                 for name in _table(raw, "materials", path)}
    job = values["job"]
    if job["sheet"] not in sheets:
        raise InputError(f"key 'job.sheet' names sheet {job['sheet']!r}, which has no [sheets.{job['sheet']}]",
                         path=path, hint="sheets defined: " + ", ".join(sorted(sheets)))
    if job["material"] not in materials:
        raise InputError(f"key 'job.material' names {job['material']!r}, which has no "
                         f"[materials.{job['material']}]", path=path,
                         hint="materials defined: " + ", ".join(sorted(materials)))
    devices = values["devices"]
    io_map = raw.get("io_map", {})
    if not isinstance(io_map, dict):
        raise InputError("'io_map' must be a table: [io_map] with NAME = ADDRESS lines", path=path)
    from fabricate.drivers.modbus_io import RegisterMap

    RegisterMap.from_mapping(io_map, path=path)  # unknown names or bad addresses: a clear error now
    return StationConfig(
        path=path,
        name=values["station"]["name"],
        jobs_root=(base / values["station"]["jobs"]),
        devices=Devices(**devices),
        calibration_file=(base / values["calibration"]["file"]),
        job=job,
        sheets=sheets,
        materials=materials,
        io_map=dict(io_map),
    )


def _table(raw: dict, name: str, path: Path) -> dict:
    if name not in raw:
        raise InputError(f"missing section [{name}]", path=path,
                         hint=f"see {DEFAULT_PATH} for every key a station file needs")
    table = raw[name]
    if not isinstance(table, dict) or not table:
        raise InputError(f"section [{name}] must hold at least one [{name}.NAME] table", path=path)
    return table


def _section(raw: dict, section: str, schema: dict, path: Path, prefix: str = "") -> dict:
    where = f"{prefix}{section}"
    if section not in raw:
        raise InputError(f"missing section [{where}]", path=path,
                         hint=f"see {DEFAULT_PATH} for every key a station file needs")
    table = raw[section]
    if not isinstance(table, dict):
        raise InputError(f"key '{where}' must be a table ([{where}])", path=path)
    _no_unknown(table, set(schema), where + ".", path)
    out = {}
    for key, (kind, default, check) in schema.items():
        name = f"{where}.{key}"
        if key not in table:
            if default is _REQUIRED:
                raise InputError(f"missing key '{name}'", path=path,
                                 hint=f"add `{key} = ...` to [{where}] (see {DEFAULT_PATH})")
            out[key] = default
            continue
        value = table[key]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise InputError(f"key '{name}' must be {_kind_name(kind)}, not {type(value).__name__} "
                             f"({value!r})", path=path)
        if check is not None and not check[0](value):
            raise InputError(f"key '{name}' {check[1]} (got {value!r})", path=path)
        out[key] = value
    return out


def _no_unknown(table: dict, known: set, prefix: str, path: Path) -> None:
    for key in table:
        if key not in known:
            close = difflib.get_close_matches(key, sorted(known), n=1)
            hint = f"did you mean '{prefix}{close[0]}'?" if close else "known keys: " + ", ".join(sorted(known))
            raise InputError(f"unknown key '{prefix}{key}'", path=path, hint=hint)


def _kind_name(kind) -> str:
    return {str: "a string", int: "an integer", float: "a number"}[kind]
