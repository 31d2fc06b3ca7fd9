"""One declaration per job parameter (:class:`Param`): its name, type, default, range and flags.

Each stage declares the job parameters it depends on (``Stage.params``, a tuple of
:class:`Param`); the job's own (whether to cut, the presets) are declared in
:mod:`rig.stages.job`. From the declarations come:

- the check of every value when a job is created (:meth:`Param.validate`, through
  :func:`rig.station.job_params`): a bad value is a :class:`ParamError` naming the parameter, the
  value and what is allowed, before any job folder exists (exit 2 on the console, 400 on the web);
- the console's options (``rig run --min-width``, ``rig foliate --min-width``: the argparse type is
  :meth:`Param.parse`, the help is ``help`` with the default);
- the web API's accepted ``params`` (every declaration with ``settable`` and ``web``);
- the list of parameters in docs/WEB.md (:func:`markdown_table`, checked by tests/rig/test_params.py).

A name is the job parameter's name from the web to the work: the job record, the web API and the
stage read the same key. Where the work's keyword is named otherwise (``sequence`` is
:func:`rig.scanning.scan_job`'s ``patterns``) the declaration says so once, in ``arg``; where an
older name is still accepted, in ``aliases``.
"""
from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from typing import Any

from geometry.errors import InputError

def _num(x) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


#: No value: a declaration without an ``off`` value.
_NONE = object()


class ParamError(InputError):
    """A job parameter's value is out of range or of the wrong type, or the name is unknown.

    A usage error: exit 2 on the console (as argparse's), 400 on the web (an InputError).
    """

    exit_code = 2


@dataclasses.dataclass(frozen=True, eq=False)  # one declaration is itself: compared by identity
class Param:
    """The declaration of one job parameter.

    Attributes
    ----------
    name : str
        The job parameter: the key of the job record, of the web API's ``params`` and of the stage.
    type : type
        ``int``, ``float``, ``str``, ``bool`` or ``dict``. A float accepts an int (made a float); an
        int accepts no float and neither a bool.
    default : object
        The value of a job that does not set it (the station configuration may override it:
        ``config``). ``REQUIRED``: the station sets it from the object.
    help : str
        What it does, for the console's help and docs/WEB.md.
    flag : str, optional
        ``rig run``'s option (``"--min-width"``); None: none.
    metavar : str, optional
    low, high : float, optional
        The range of a number; ``low_open``: ``low`` itself is out (more than 0).
    choices : tuple, optional
        The values allowed.
    off : object, optional
        One value allowed besides the range (0 for "off", ``"auto"``).
    optional : bool
        None is a value (the work decides); otherwise None means "the default".
    check : callable(value) -> str or None, optional
        A further check: what is wrong with ``value``, or None.
    allowed : str, optional
        How the allowed values read, when the range and choices do not say it.
    unit : str, optional
        ``"mm"``, ``"s"``.
    aliases : tuple of str
        Older names the web API and :func:`rig.station.job_params` still accept.
    flag_aliases : tuple of str
        Older spellings of the option.
    switches : tuple of (flag, value, help)
        Options without an argument that set the parameter to ``value`` (``--no-cut``).
    config : str, optional
        The key of the station configuration's ``[job]`` that overrides ``default``.
    arg : str, optional
        The keyword of the stage's work function, when it is not ``name``.
    within : str, optional
        Kept in the job inside this dict parameter (``scan_options``), under ``arg or name``, when
        set to another value than the default.
    settable : bool
        A job's creator may set it (False: the station sets it from the object and ``--sim``).
    web : bool
        The web API accepts it (False: the station's own, such as the laser's port).
    stored : bool
        Kept in the job (False: read when the job is made, and gives other parameters: a preset).
    """

    name: str
    type: type
    default: Any
    help: str
    flag: str | None = None
    metavar: str | None = None
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple | None = None
    off: Any = _NONE
    optional: bool = False
    check: Callable[[Any], str | None] | None = None
    allowed: str | None = None
    unit: str | None = None
    aliases: tuple[str, ...] = ()
    flag_aliases: tuple[str, ...] = ()
    switches: tuple[tuple[str, Any, str], ...] = ()
    config: str | None = None
    arg: str | None = None
    within: str | None = None
    settable: bool = True
    web: bool = True
    stored: bool = True

    @property
    def names(self) -> tuple[str, ...]:
        """The name and its aliases."""
        return (self.name, *self.aliases)

    def allowed_text(self) -> str:
        """What values are allowed, as a person reads it (``a number more than 0 (mm)``)."""
        if self.allowed:
            return self.allowed + (", or null" if self.optional else "")
        if self.choices is not None:
            text = "one of " + ", ".join(str(c) for c in self.choices)
        elif self.type is bool:
            text = "true or false"
        elif self.type in (int, float):
            kind = "a whole number" if self.type is int else "a number"
            if self.low == 0 and self.low_open:
                text = "positive" + (f", {kind} of at most {_num(self.high)}" if self.high is not None
                                     else ("" if self.type is float else f", {kind}"))
            elif self.low is not None and self.high is not None and not self.low_open:
                text = f"{kind} from {_num(self.low)} to {_num(self.high)}"
            elif self.low is not None:
                text = f"{kind} {'more than' if self.low_open else 'of at least'} {_num(self.low)}"
                if self.high is not None:
                    text += f" and at most {_num(self.high)}"
            elif self.high is not None:
                text = f"{kind} of at most {_num(self.high)}"
            else:
                text = kind
            if self.unit:
                text += f" ({self.unit})"
        elif self.type is dict:
            text = "an object"
        else:
            text = "a text"
        if self.off is not _NONE:
            text += f", or {self.off!r}" if isinstance(self.off, str) else f", or {_num(self.off)} for off"
        if self.optional:
            text += ", or null"
        return text

    def validate(self, value):
        """``value`` checked (a float parameter's int made a float); ParamError when out of range."""
        given = value
        if value is None and self.optional:
            return None
        if self.off is not _NONE and value == self.off and type(value) is not bool:
            return float(value) if self.type is float and not isinstance(value, str) else value
        ok, value = self._typed(value)
        if ok and self.type in (int, float):
            if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
                ok = False
            if self.high is not None and value > self.high:
                ok = False
        if ok and self.choices is not None and value not in self.choices:
            ok = False
        if ok and self.check is not None and self.check(value) is not None:
            ok = False
        if not ok:
            raise ParamError(f"job parameter {self.name} = {given!r} is not allowed: it must be "
                             f"{self.allowed_text()}" + (f" ({self.help})" if len(self.help) < 80 else ""),
                             hint=f"the default is {self.default!r}" if self.default is not None else None)
        return value

    def _typed(self, value):
        if self.type is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return False, value
            value = float(value)
            return math.isfinite(value), value
        if self.type is int:
            return (isinstance(value, int) and not isinstance(value, bool)), value
        return isinstance(value, self.type), value

    def parse(self, text: str):
        """The value of a command-line text: argparse's ``type`` (its error exits 2)."""
        import argparse

        try:
            if self.optional and text.lower() in ("none", "null"):
                return self.validate(None)
            if self.off is not _NONE and isinstance(self.off, str) and text == self.off:
                return self.off
            value = self.type(text) if self.type in (int, float, str) else text
        except ValueError:
            kind = {int: "a whole number", float: "a number"}.get(self.type, "a value")
            raise argparse.ArgumentTypeError(f"not {kind}: {text!r} (it must be {self.allowed_text()})") from None
        try:
            return self.validate(value)
        except ParamError:  # argparse names the option: "argument --min-width: must be ..."
            raise argparse.ArgumentTypeError(f"must be {self.allowed_text()}, got {text}") from None

    def flag_help(self, default=_NONE) -> str:
        """The option's help: ``help`` with the default (``default``: the command's own)."""
        default = self.default if default is _NONE else default
        if default is None or self.type is bool or self.switches:
            return self.help
        shown = f"{default:g}" if isinstance(default, float) else str(default)
        return f"{self.help} (default {shown}{' ' + self.unit if self.unit else ''})"


def work_args(params: dict, declared) -> dict:
    """The keyword arguments of a stage's work function: the job's ``params`` of the declarations
    ``declared``, under each one's ``arg`` (or name); a job made before one was declared gets its
    default."""
    return {p.arg or p.name: params.get(p.name, p.default) for p in declared}


def add_flag(parser, param: Param, *, default=None, help: str | None = None, from_config: bool = False):
    """Add ``param``'s option(s) to an argparse ``parser`` or group, checked by the declaration.

    ``default``: the option's default (None: the job's, from the station configuration or the
    declaration). ``from_config``: the help says the station configuration gives the default.
    """
    if param.switches:
        group = parser.add_mutually_exclusive_group() if len(param.switches) > 1 else parser
        for flag, value, text in param.switches:
            group.add_argument(flag, dest=param.name, action="store_const", const=value, help=text)
        return
    if help is None:
        help = param.flag_help(default if default is not None else _NONE)
        if from_config and param.config:
            help = help.replace("(default ", f"(default: [job] {param.config} of the configuration, ", 1)
    kwargs = {"choices": param.choices} if param.choices is not None else {"type": param.parse}
    parser.add_argument(param.flag, *param.flag_aliases, dest=param.name, default=default,
                        metavar=param.metavar if param.choices is None else None, help=help, **kwargs)


def markdown_table(params) -> str:
    """docs/WEB.md's list of the job parameters ``params``: one row each, from the declarations."""
    rows = ["| parameter | `rig run` | allowed | default | what it is |", "|---|---|---|---|---|"]
    for p in params:
        flags = [p.flag, *p.flag_aliases] if p.flag else [s[0] for s in p.switches]
        name = f"`{p.name}`" + "".join(f" (or `{a}`)" for a in p.aliases)
        default = "none" if p.default is None else f"`{json.dumps(p.default)}`"
        if p.config:
            default = f"`[job] {p.config}` of the configuration" + ("" if p.default is None else f", else {default}")
        where = f"; kept in `{p.within}`" + (f" as `{p.arg}`" if p.arg else "") if p.within else ""
        rows.append(f"| {name} | {', '.join(f'`{f}`' for f in flags) or '-'} | {p.allowed_text()} "
                    f"| {default} | {p.help}{where} |")
    return "\n".join(rows) + "\n"
