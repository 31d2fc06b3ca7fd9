"""``rig serve``: the operator's web console (docs/WEB.md), on this machine's address by default.

Any address other than a loopback one needs the token generated on the first start (printed
once, kept in the station's configuration folder as ``web-token``, mode 0600).
"""
from __future__ import annotations

import sys

from ._common import station_config


def register(subparsers) -> None:
    p = subparsers.add_parser("serve", help="the web console: jobs, live progress, pause/resume/abort/frame",
                              description="Serve the station's web console. Exit codes: docs/STATION.md; "
                                          "the API: docs/WEB.md.")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1; any other needs the token)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    p.add_argument("--config", metavar="FILE", help="station configuration (default: $LEAFWEAVE_CONFIG, "
                   "./station.toml, or the packaged default)")
    p.add_argument("--jobs", metavar="DIR", help="jobs root (default: [station] jobs of the configuration)")
    p.add_argument("--sim", action="store_true", help="run jobs on the simulators (emulated laser and station)")
    p.add_argument("--sim-time-scale", type=float, default=50.0, metavar="F",
                   help="with --sim: the emulated laser runs F times faster than real time (default 50)")
    p.set_defaults(func=run)


def serve_settings(args):
    """The console, the token (None on a loopback address) and whether the host is local."""
    from rig.jobstore import JobStore
    from rig.web.auth import config_folder, is_loopback, load_or_create_token
    from rig.web.console import Console

    from ._common import jobs_root

    config = station_config(args)
    store = JobStore(jobs_root(args, config))
    console = Console(config, store, sim=args.sim, sim_time_scale=args.sim_time_scale)
    local = is_loopback(args.host)
    token = None
    if not local:
        token, created = load_or_create_token(config_folder(config))
        if created:
            print(f"rig serve: the console's token (shown this once; kept in "
                  f"{config_folder(config) / 'web-token'}):\n  {token}", file=sys.stderr, flush=True)
    return console, token, local


def run(args) -> int:
    import uvicorn

    from rig.web.app import create_app

    console, token, local = serve_settings(args)
    app = create_app(console, token=token, local=local)
    print(f"rig serve: http://{args.host}:{args.port}/ (jobs: {console.store.root})", file=sys.stderr, flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning")
    return 0
