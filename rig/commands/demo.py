"""``rig demo``: the whole simulated capture-to-cut on a sample object built in code.

Everything is simulated: the projector and camera scan the sample on a turntable, the views are
merged into a mesh, the conformal map cuts it into woven strips, the strips are laid out on
sheets, and the G-code is streamed to an emulated GRBL laser. It needs no data files and leaves
every artifact in the job folder (default ``demo_out/``), with pictures and a summary table.

The defaults are chosen so the demo takes a few minutes on a 2-core machine.
"""
from __future__ import annotations

from pathlib import Path

from .run import add_job_options, job_overrides

#: The demo's choices where the station defaults are for real work (few views, small images, a
#: coarser mesh), for speed. The strips are the station's own (its configuration's ``[job]``
#: strips, strips_v and size_mm, and the foliate stage's minimum width): what an operator gets.
DEMO = {"sample": "ring", "views": 6, "target_vertices": 4000, "closed": True, "camera_scale": 0.5}


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="simulated capture-to-cut on a built-in sample object",
                              description='The whole simulated capture-to-cut on a sample object built in code; leaves every artifact, pictures and a summary.')
    p.add_argument("--out", metavar="DIR", default="demo_out", help="jobs root of the demo (default: demo_out)")
    p.add_argument("--sample", default=DEMO["sample"], help="sample object (ring, vase, dome)")
    p.add_argument("--config", metavar="FILE", help="station configuration (devices are simulated anyway)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_job_options(p)
    p.set_defaults(func=run)


def sample_mesh(name: str, folder: Path) -> Path:
    """Build the sample object ``name`` in code and write it as PLY; return its path."""
    from geometry.files import atomic_path
    from geometry.mesh_io import write_ply
    from rig.device_registry import open_backend

    V, F = open_backend("sample_object", "sim", name=name)
    path = folder / f"{name}.ply"
    with atomic_path(path) as tmp:
        write_ply(tmp, V, F)
    return path


def run(args) -> int:
    from rig.config import load_config
    from rig.jobstore import JobStore
    from rig.station import job_params

    from .run import run_new_job

    args.sim = True
    config = load_config(args.config, sim=True)
    store = JobStore(Path(args.out))
    obj = sample_mesh(args.sample, store.root / "samples")
    overrides = {k: v for k, v in DEMO.items() if k != "sample"}
    overrides.update({k: v for k, v in job_overrides(args).items() if v is not None})
    params = job_params(config, object_path=obj, sim=True, **overrides)
    if args.name is None:
        import time

        args.name = time.strftime(f"demo-{args.sample}-%Y%m%d-%H%M%S")
    return run_new_job(args, config, store, params)
