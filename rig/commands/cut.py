"""``rig cut FILE.gcode|DIR/sheets --port URL [--io HOST:PORT] [--check] [--json] [--sim]``.

Streams the G-code to the GRBL controller (fabricate.cutting.cut_files) with the station's
interlocks watched over Modbus. Ctrl-C pauses (feed hold, laser enable off; Enter resumes), a second
Ctrl-C aborts safely. The stream log (lines sent and acknowledged, pauses, trips) is written to
``DIR/cut_log.json`` or ``FILE.cut.json``.
"""
from __future__ import annotations

import contextlib
import sys
from pathlib import Path

from ._common import print_json, reporter

SIM_TIME_SCALE = 20.0  # the simulated laser runs 20 times faster than a real one
DEFAULT_BED = (600.0, 400.0)  # the packaged default sheet preset, when neither --bed nor a station says


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "cut", help="stream G-code to the GRBL laser with the interlocks watched",
        description="Stream FILE.gcode, or every sheet_*.gcode of DIR, to a GRBL 1.1 controller in "
                    "laser mode by character counting. With --io (or a station configuration) the "
                    "lid and emergency stop are watched: opening either holds the job and switches "
                    "laser enable off; close it and press Enter to resume. Ctrl-C pauses, a second "
                    "Ctrl-C aborts (feed hold, soft reset, laser off).")
    p.add_argument("target", metavar="FILE.gcode|DIR", help="a G-code file or a folder of sheet_*.gcode")
    p.add_argument("--port", metavar="URL",
                   help="controller: /dev/ttyUSB0, socket://HOST:PORT or rfc2217://HOST:PORT "
                        "(default: devices.grbl_port of the station configuration)")
    p.add_argument("--io", metavar="HOST:PORT",
                   help="station I/O module over Modbus TCP (or rtu:DEVICE@BAUD) (default: "
                        "devices.modbus_host of the station configuration)")
    p.add_argument("--check", action="store_true", help="run the whole job through GRBL's check mode ($C) first")
    p.add_argument("--start", type=int, default=0, metavar="LINE",
                   help="resume the first file from this line (laser off on the way there)")
    p.add_argument("--bed", metavar="WxH",
                   help="bed size in mm that every coordinate must lie inside (default: the station's "
                        "sheet preset, else 600x400); the G-code is checked before anything moves")
    p.add_argument("--config", metavar="FILE", help="station configuration (default: $LEAFWEAVE_CONFIG or ./station.toml)")
    p.add_argument("--sim", action="store_true", help="cut on the GRBL and Modbus station emulators")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on standard output")
    p.set_defaults(func=run)


def _station_config(args):
    """The station configuration, if one was given or found (not the packaged default); else None."""
    from rig.config import DEFAULT_PATH, find_config_path, load_config

    path = find_config_path(args.config)
    if path.resolve() == DEFAULT_PATH.resolve() and not args.config:
        return None
    return load_config(path)


def _station_devices(args):
    """(port, io, device_id, io_map) from a station configuration, if there is one."""
    config = _station_config(args)
    if config is None:
        return None, None, 1, None
    from fabricate.drivers.modbus_io import RegisterMap

    devices = config.devices
    io_map = RegisterMap.from_mapping(config.io_map, path=config.path)
    return devices.grbl_port, devices.modbus_host, devices.modbus_device_id, io_map


def _bed(args):
    """The bed (width, height) in mm that every G-code coordinate must lie inside."""
    from fabricate.layout import parse_sheet

    if args.bed:
        return parse_sheet(args.bed)
    config = None if args.sim else _station_config(args)
    if config is not None:
        sheet = config.sheet()
        return sheet.width, sheet.height
    return DEFAULT_BED


def run(args) -> int:
    from fabricate.cutting import JobControl, cut_files, find_gcode, sigint_pauses
    from geometry.errors import InputError, SafetyStop
    from geometry.files import atomic_write_json

    from fabricate.gcode_check import check_gcode_file
    from rig.cutting_job import stdin_resumes
    from rig.device_registry import open_backend

    files = find_gcode(args.target)
    bed = _bed(args)
    for path in files:  # refuse the whole job before any motion if one file breaks a rule
        check_gcode_file(path, bed=bed)
    target = Path(args.target)
    log_path = target / "cut_log.json" if target.is_dir() else target.with_suffix(".cut.json")
    rep = reporter(args)
    say = rep.message
    control = JobControl()
    record = {"files": [str(f) for f in files], "sent": None, "acknowledged": None}

    def on_sent(line_no):
        record["sent"] = line_no

    def on_ack(line_no):
        record["acknowledged"] = line_no

    def before_sheet(index, path):
        if sys.stdin and sys.stdin.isatty() and not args.json:
            say(f"load the sheet for {path.name} ({index + 1}/{len(files)}), close the lid and press Enter")
            sys.stdin.readline()

    with contextlib.ExitStack() as stack:
        port, io, device_id, io_map = args.port, args.io, 1, None
        if args.sim:
            sim_port, sim_io = stack.enter_context(
                open_backend("cut", "sim", time_scale=SIM_TIME_SCALE, bed_mm=bed))
            port, io = port or sim_port, io or sim_io
            say(f"simulated controller at {sim_port}, station I/O at {sim_io}")
        elif port is None or io is None:
            cfg_port, cfg_io, device_id, io_map = _station_devices(args)
            port, io = port or cfg_port, io or cfg_io
        if port is None or port == "sim":
            raise InputError("no controller port given", hint="use --port URL (e.g. /dev/ttyUSB0), --sim, "
                                                              "or a station configuration")
        if io == "sim":
            io = None
        if io is None:
            say("warning: no station I/O (--io or a station configuration): no interlock is watched; "
                "the lid and emergency stop are NOT monitored by this cut")
        stdin_resumes(control)
        stack.enter_context(sigint_pauses(control))
        with rep.stage("cut") as progress:
            try:
                summary = cut_files(files, port=port, io=io, check=args.check, start=args.start,
                                    on_sent=on_sent, on_ack=on_ack, progress=progress, control=control,
                                    before_sheet=before_sheet, io_device_id=device_id, io_map=io_map)
            except BaseException as exc:
                record["error"] = str(exc)
                atomic_write_json(log_path, record)
                if isinstance(exc, SafetyStop) and control.abort_requested:
                    say(f"rig cut: {exc}")
                    return 130
                raise
    summary["log"] = str(log_path)
    record.update(summary)
    atomic_write_json(log_path, record)
    if args.json:
        print_json(summary)
    else:
        acked = sum(s["acknowledged"] for s in summary["sheets"])
        say(f"cut {len(summary['sheets'])} sheet(s), {acked} lines acknowledged in "
            f"{summary['timings_s']['total']:.1f} s; log: {log_path}")
        for trip in summary["interlock_trips"]:
            say(f"  interlock tripped: {trip['reason']}")
    return 0
