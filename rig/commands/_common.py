"""What the station's commands share: options, opening the store, printing summaries."""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from rig.config import StationConfig, load_config
from rig.jobstore import JobStore, open_job
from rig.progress import ProgressReporter


def add_station_options(parser, *, sim: bool = True) -> None:
    """``--config``, ``--jobs``, ``--json`` (and ``--sim``) for a station command."""
    parser.add_argument("--config", metavar="FILE",
                        help="station configuration (default: $LEAFWEAVE_CONFIG, ./station.toml, "
                             "or the packaged default)")
    parser.add_argument("--jobs", metavar="DIR", help="jobs root (default: [station] jobs of the configuration)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON on standard output")
    if sim:
        parser.add_argument("--sim", action="store_true", help="use the simulators for every device")


def degrees_or_off(text):
    """An argparse type for ``--quasi-conformal``: degrees from 0 (conformal) to 45."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r} (give degrees such as 15, or 0 for conformal)") from None
    if not (math.isfinite(value) and 0 <= value <= 45):
        raise argparse.ArgumentTypeError(f"must be degrees from 0 (conformal) to 45, got {text}")
    return value


def add_nest_options(parser, *, defaults: bool = False) -> None:
    """``--nest fast|thorough`` and ``--nest-seconds S``, the layout stage's declarations (with
    ``defaults=False``, None stands for the job's or the station's value)."""
    from rig.stages.layout import NEST, NEST_SECONDS
    from rig.stages.param import add_flag

    for param in (NEST, NEST_SECONDS):
        add_flag(parser, param, default=param.default if defaults else None)


def station_config(args) -> StationConfig:
    return load_config(getattr(args, "config", None), sim=bool(getattr(args, "sim", False)))


def jobs_root(args, config: StationConfig) -> Path:
    return Path(args.jobs) if getattr(args, "jobs", None) else config.jobs_root


def open_store(args, *, create: bool = True) -> tuple[StationConfig, JobStore]:
    """The configuration and the job store; ``create=False`` for commands that only look."""
    config = station_config(args)
    return config, JobStore(jobs_root(args, config), create=create)


def open_job_arg(args, spec: str):
    config = station_config(args)
    store, job = open_job(spec, jobs_root(args, config))
    return config, store, job


def reporter(args) -> ProgressReporter:
    """Bars only on a terminal and never with --json; stage messages always go to stderr."""
    return ProgressReporter(False if getattr(args, "json", False) else None)


def print_json(obj) -> None:
    from geometry.files import _json_default

    sys.stdout.write(json.dumps(obj, indent=2, default=_json_default) + "\n")
