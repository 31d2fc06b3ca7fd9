"""The JSON documents the console serves about jobs: the status (``rig status --json``) and a row."""
from __future__ import annotations

import json


def job_status(job) -> dict:
    """Exactly ``rig status --json``'s document (schema ``leafweave.job-status/1``)."""
    from ..station import plan_stages

    from geometry.files import _json_default  # what `rig status --json` prints with

    return json.loads(json.dumps(job.status(plan=plan_stages(job.params)), default=_json_default))


def job_row(job) -> dict:
    """One line of the jobs page: the job, its state, its stage, when it last moved."""
    status = job_status(job)
    running = [s["stage"] for s in status["stages"] if s["status"] == "running"]
    return {"job": status["job"], "state": status["state"], "stage": running[0] if running else None,
            "updated": status["updated"], "created": status["created"], "owner_pid": status["owner_pid"],
            "object": status["params"].get("object")}
