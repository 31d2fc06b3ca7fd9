"""Material presets: per operation laser power, speed and passes, and the kerf of the cut.

The built-in presets live in ``fabricate/materials.toml`` (paper, card, leather, plywood). Users
add or override materials with their own file of the same form (``--materials FILE``).
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from geometry.errors import InputError

OPERATIONS = ("engrave", "score", "cut")
MAX_POWER = 1000          # GRBL's $30 default: S1000 is full power
BUILTIN_FILE = Path(__file__).with_name("materials.toml")


@dataclass(frozen=True)
class Operation:
    """One laser operation.

    Attributes
    ----------
    power : int
        S word, 0 to ``MAX_POWER``.
    speed : float
        Feed rate, mm/min.
    passes : int
    kerf_mm : float
        Width of the burnt line (used for cuts: the outline is offset by half of it).
    """

    power: int
    speed: float
    passes: int = 1
    kerf_mm: float = 0.0


@dataclass(frozen=True)
class Material:
    """A material preset: a name, a description and the three operations."""

    name: str
    description: str
    thickness_mm: float
    engrave: Operation
    score: Operation
    cut: Operation
    source: str = ""

    def operation(self, name: str) -> Operation:
        """The operation called ``name`` (one of :data:`OPERATIONS`)."""
        if name not in OPERATIONS:
            raise KeyError(name)
        return getattr(self, name)

    @property
    def kerf_mm(self) -> float:
        return self.cut.kerf_mm

    def to_dict(self) -> dict:
        ops = {n: {"power": o.power, "speed": o.speed, "passes": o.passes, "kerf_mm": o.kerf_mm}
               for n in OPERATIONS for o in [self.operation(n)]}
        return {"name": self.name, "description": self.description,
                "thickness_mm": self.thickness_mm, "source": self.source, **ops}


def _operation(name, op_name, table, path) -> Operation:
    where = f"material {name!r}, operation {op_name!r}"
    if not isinstance(table, dict):
        raise InputError(f"{where} must be a table such as {{ power = 300, speed = 1500, passes = 1 }}",
                         path=path)
    unknown = set(table) - {"power", "speed", "passes", "kerf_mm"}
    if unknown:
        raise InputError(f"{where}: unknown keys {sorted(unknown)}", path=path,
                         hint="allowed: power, speed, passes, kerf_mm")
    try:
        power = table["power"]
        speed = table["speed"]
    except KeyError as exc:
        raise InputError(f"{where} lacks {exc.args[0]!r}", path=path) from None
    passes = table.get("passes", 1)
    kerf = table.get("kerf_mm", 0.0)
    if isinstance(power, bool) or not isinstance(power, (int, float)) or not 0 <= power <= MAX_POWER:
        raise InputError(f"{where}: power must be a number from 0 to {MAX_POWER}, not {power!r}",
                         path=path)
    if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not speed > 0:
        raise InputError(f"{where}: speed must be a positive feed rate in mm/min, not {speed!r}",
                         path=path)
    if isinstance(passes, bool) or not isinstance(passes, int) or not 1 <= passes <= 100:
        raise InputError(f"{where}: passes must be a whole number from 1 to 100, not {passes!r}",
                         path=path)
    if isinstance(kerf, bool) or not isinstance(kerf, (int, float)) or not 0 <= kerf <= 5:
        raise InputError(f"{where}: kerf_mm must be from 0 to 5 mm, not {kerf!r}", path=path)
    return Operation(int(round(power)), float(speed), int(passes), float(kerf))


def parse_materials(document: dict, *, path=None) -> dict:
    """Materials from a parsed TOML document: ``{name: Material}``."""
    out = {}
    for name, table in document.items():
        if not isinstance(table, dict):
            raise InputError(f"{name!r} must be a table [name] with cut, score and engrave", path=path)
        missing = [op for op in OPERATIONS if op not in table]
        if missing:
            raise InputError(f"material {name!r} lacks {', '.join(missing)}", path=path,
                             hint="each material needs cut, score and engrave operations")
        thickness = table.get("thickness_mm", 0.0)
        if not isinstance(thickness, (int, float)) or thickness < 0:
            raise InputError(f"material {name!r}: thickness_mm must be a number >= 0", path=path)
        out[name] = Material(
            name=name, description=str(table.get("description", name)),
            thickness_mm=float(thickness),
            **{op: _operation(name, op, table[op], path) for op in OPERATIONS},
            source=str(path) if path else "",
        )
    return out


def load_materials(path=None) -> dict:
    """The built-in presets, updated with (and overridden by) the materials in ``path``."""
    mats = _read(BUILTIN_FILE)
    if path is not None:
        mats.update(_read(Path(path)))
    return mats


def _read(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("materials file not found", path=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read materials file: {exc}", path=path) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"materials file is not valid TOML: {exc}", path=path) from None
    return parse_materials(doc, path=path)


def get_material(name: str, path=None) -> Material:
    """The material called ``name`` from the built-in presets and the user's file ``path``."""
    mats = load_materials(path)
    try:
        return mats[name]
    except KeyError:
        raise InputError(f"unknown material {name!r}",
                         hint=f"choose one of {', '.join(sorted(mats))}, or add it with --materials FILE",
                         path=path) from None
