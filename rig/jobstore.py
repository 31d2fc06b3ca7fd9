"""The job store: a folder of artifacts per job, and the records of every job in one SQLite file.

Layout of a jobs root::

    JOBS/jobs.sqlite            records of every job (WAL mode)
    JOBS/<job id>/...           the job's artifacts (views/, mesh.ply, strips.json, sheets/, ...)

Records per job: its state and the history of transitions (with reasons), per stage the
parameters it ran with, its status, timings and summary, the SHA-256 checksums of the artifacts
it wrote, and per G-code file the last line SENT to the controller and the last line it
ACKNOWLEDGED. Both matter after a crash: a controller keeps executing what it has buffered when its
host dies, so "acknowledged" undercounts what ran and "sent" is what the job must resume from.
Notes (``Job.set_note``) keep what a stage needs on its next run: the cut keeps its last lost
connection, whose ``may_still_move`` decides the line it resumes from.

Stage names are those of the stage registry (:mod:`rig.stages`); states recorded under a name since
changed (``merging``, now ``meshing``) are read under the new one.

WAL mode with ``synchronous=NORMAL``: a commit is durable against a killed process (the WAL is
in the OS's hands) and cheap enough to record every G-code line as it is sent. Each write is one
transaction, so a SIGKILL leaves the records as they were before or after it, never between.

Stage artifacts are written by the stages through ``geometry.files.atomic_path`` (temporary name,
then rename); the store only records and verifies their checksums.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import re
import sqlite3
import threading
import time
from pathlib import Path

from geometry.errors import InputError, JobStateError

from .stages import RENAMED_STATES, STAGE_NAMES
from .stages import STAGES as _REGISTRY
from .state_machine import State, StateMachine

log = logging.getLogger(__name__)

DB_NAME = "jobs.sqlite"
SCHEMA_VERSION = 1

#: The stages a job runs, in order (their records' names), and the state the station is in while
#: doing each: both read from the stage registry.
STAGES = STAGE_NAMES
STAGE_STATE = {s.name: State(s.state) for s in _REGISTRY}

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY, dir TEXT NOT NULL, state TEXT NOT NULL,
    created REAL NOT NULL, updated REAL NOT NULL,
    params TEXT NOT NULL DEFAULT '{}',
    owner_pid INTEGER, owner_start TEXT
);
CREATE TABLE IF NOT EXISTS transitions (
    job TEXT NOT NULL, seq INTEGER NOT NULL, source TEXT NOT NULL, target TEXT NOT NULL,
    reason TEXT NOT NULL, at REAL NOT NULL, PRIMARY KEY (job, seq)
);
CREATE TABLE IF NOT EXISTS stages (
    job TEXT NOT NULL, stage TEXT NOT NULL, status TEXT NOT NULL, params TEXT NOT NULL,
    started REAL, finished REAL, seconds REAL, summary TEXT, error TEXT,
    PRIMARY KEY (job, stage)
);
CREATE TABLE IF NOT EXISTS artifacts (
    job TEXT NOT NULL, stage TEXT NOT NULL, path TEXT NOT NULL, sha256 TEXT NOT NULL,
    bytes INTEGER NOT NULL, PRIMARY KEY (job, path)
);
CREATE TABLE IF NOT EXISTS notes (
    job TEXT NOT NULL, key TEXT NOT NULL, value TEXT NOT NULL, at REAL NOT NULL, PRIMARY KEY (job, key)
);
CREATE TABLE IF NOT EXISTS gcode (
    job TEXT NOT NULL, file TEXT NOT NULL, position INTEGER NOT NULL, lines INTEGER NOT NULL,
    last_sent INTEGER NOT NULL DEFAULT 0, last_acked INTEGER NOT NULL DEFAULT 0,
    done INTEGER NOT NULL DEFAULT 0, at REAL, PRIMARY KEY (job, file)
);
"""

_JOB_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,79}$")


def canonical_json(obj) -> str:
    """JSON with sorted keys and no spaces: equal parameters give equal text."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def file_sha256(path) -> str:
    """Return the SHA-256 hex digest of a file, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def process_start_token(pid: int) -> str | None:
    """Return something that identifies process ``pid`` across pid reuse (its start time on Linux)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # Field 22 (starttime) counts from after the ")" closing the command name.
    fields = stat[stat.rfind(")") + 2:].split()
    return fields[19] if len(fields) > 19 else None


def process_alive(pid: int | None, start_token: str | None) -> bool:
    """Return True when ``pid`` runs and is the same process that recorded ``start_token``."""
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    if start_token is None:
        return True
    current = process_start_token(pid)
    if current is None:
        return True
    if current != start_token:
        return False
    # A SIGKILLed child that nobody has reaped yet still answers kill(0): it is not alive.
    try:
        state = Path(f"/proc/{pid}/stat").read_text()
        return state[state.rfind(")") + 2:].split()[0] != "Z"
    except OSError:
        return False


class JobStore:
    """The records of every job under one jobs root.

    Parameters
    ----------
    root : str or os.PathLike
        The jobs root. Created with its database when missing, if ``create``.
    create : bool
        False for commands that only look at jobs: a missing jobs root is then an InputError.
    """

    def __init__(self, root, *, create: bool = True):
        self.root = Path(root).resolve()
        if self.root.exists() and not self.root.is_dir():
            raise InputError("the jobs root is not a folder", path=self.root,
                             hint="give --jobs a folder (it is created when missing)")
        if not create and not (self.root / DB_NAME).is_file():
            raise InputError("no jobs here (no jobs.sqlite)", path=self.root,
                             hint="give --jobs the jobs folder of `rig run` or `rig demo` (demo: demo_out)")
        self.root.mkdir(parents=True, exist_ok=True)
        self.db_path = self.root / DB_NAME
        self._lock = threading.RLock()
        try:
            self._db = sqlite3.connect(self.db_path, timeout=30.0, isolation_level=None,
                                       check_same_thread=False)
            self._db.row_factory = sqlite3.Row
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute("PRAGMA busy_timeout=30000")
            self._db.executescript(_SCHEMA)
            row = self._db.execute("SELECT value FROM meta WHERE key='schema'").fetchone()
            if row is None:
                self._db.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
            elif int(row["value"]) != SCHEMA_VERSION:
                raise InputError(f"job database has schema {row['value']}, this rig reads {SCHEMA_VERSION}",
                                 path=self.db_path, hint="use a new --jobs folder")
        except sqlite3.DatabaseError as exc:
            raise InputError(f"cannot open the job database: {exc}", path=self.db_path,
                             hint="is it a Leafweave jobs folder? give --jobs another folder") from None

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @contextlib.contextmanager
    def transaction(self):
        """One write transaction (``BEGIN IMMEDIATE``: other processes wait, nobody interleaves)."""
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def query(self, sql: str, args=()) -> list[sqlite3.Row]:
        with self._lock:
            return self._db.execute(sql, args).fetchall()

    # --- jobs -----------------------------------------------------------------------------------
    def create(self, job_id: str | None = None, *, params: dict | None = None) -> "Job":
        """Create a new job (folder and record) in state ``idle`` and return it.

        ``job_id`` defaults to a time stamp. Job ids are folder names: letters, digits, ``._-``.
        """
        if job_id is None:
            job_id = time.strftime("job-%Y%m%d-%H%M%S")
            base, n = job_id, 1
            while self.query("SELECT 1 FROM jobs WHERE id=?", (job_id,)) or (self.root / job_id).exists():
                n += 1
                job_id = f"{base}-{n}"
        if not _JOB_ID.match(job_id):
            raise InputError(f"job name {job_id!r} is not a valid folder name",
                             hint="use letters, digits, '.', '_' and '-' (at most 80 characters)")
        if self.query("SELECT 1 FROM jobs WHERE id=?", (job_id,)):
            raise JobStateError(f"job {job_id} exists already", path=self.root / job_id,
                                hint="pick another name, or `rig resume` it")
        job_dir = self.root / job_id
        job_dir.mkdir(parents=True, exist_ok=True)
        now = time.time()
        with self.transaction() as db:
            db.execute("INSERT INTO jobs (id, dir, state, created, updated, params) VALUES (?,?,?,?,?,?)",
                       (job_id, job_id, State.IDLE.value, now, now, canonical_json(params or {})))
        return Job(self, job_id)

    def job(self, job_id: str) -> "Job":
        """Return the job ``job_id``; InputError naming the known jobs when there is none."""
        if not self.query("SELECT 1 FROM jobs WHERE id=?", (job_id,)):
            known = [r["id"] for r in self.query("SELECT id FROM jobs ORDER BY created DESC LIMIT 5")]
            raise InputError(f"no job {job_id!r} in this jobs folder", path=self.root,
                             hint=("recent jobs: " + ", ".join(known)) if known else
                             "there are no jobs here yet; see `rig jobs --jobs DIR`")
        return Job(self, job_id)

    def jobs(self) -> list["Job"]:
        """All jobs, newest first."""
        return [Job(self, r["id"]) for r in self.query("SELECT id FROM jobs ORDER BY created DESC, id")]

    def latest(self) -> "Job | None":
        rows = self.query("SELECT id FROM jobs ORDER BY created DESC, rowid DESC LIMIT 1")
        return Job(self, rows[0]["id"]) if rows else None


def open_job(spec: str, jobs_root=None) -> tuple[JobStore, "Job"]:
    """Open a job from what an operator types: a job id in ``jobs_root``, or a job folder's path.

    Returns the store (close it when done) and the job.
    """
    if jobs_root is not None and (Path(jobs_root) / DB_NAME).is_file() and _JOB_ID.match(spec):
        store = JobStore(jobs_root, create=False)
        if store.query("SELECT 1 FROM jobs WHERE id=?", (spec,)):
            return store, store.job(spec)
        store.close()
    path = Path(spec).resolve()
    if path.is_dir() and (path.parent / DB_NAME).is_file():
        store = JobStore(path.parent, create=False)
        return store, store.job(path.name)
    where = f" in {jobs_root}" if jobs_root is not None else ""
    raise InputError(f"no job {spec!r}{where}",
                     hint="give the job's folder, or its id with --jobs DIR (see `rig jobs`)")


class Job:
    """One job: its folder and its records. Cheap to create; every property reads the database."""

    def __init__(self, store: JobStore, job_id: str):
        self.store = store
        self.id = job_id
        self.dir = store.root / job_id

    def __repr__(self) -> str:
        return f"Job({self.id!r}, state={self.state.value})"

    def _row(self) -> sqlite3.Row:
        return self.store.query("SELECT * FROM jobs WHERE id=?", (self.id,))[0]

    @property
    def state(self) -> State:
        return State(self._row()["state"])

    @property
    def params(self) -> dict:
        return json.loads(self._row()["params"])

    def set_params(self, params: dict) -> None:
        with self.store.transaction() as db:
            db.execute("UPDATE jobs SET params=?, updated=? WHERE id=?",
                       (canonical_json(params), time.time(), self.id))

    def path(self, relpath: str) -> Path:
        return self.dir / relpath

    # --- state ----------------------------------------------------------------------------------
    def move(self, target: State | str, reason: str):
        """Move the job's state machine and store the transition, atomically.

        The current state is re-read inside the write transaction, so two processes cannot both
        make a move from the same state. Raises JobStateError for an illegal move.
        """
        with self.store.transaction() as db:
            current = db.execute("SELECT state FROM jobs WHERE id=?", (self.id,)).fetchone()["state"]
            machine = StateMachine(current)
            transition = machine.move(target, reason)
            seq = db.execute("SELECT COALESCE(MAX(seq), 0) + 1 FROM transitions WHERE job=?",
                             (self.id,)).fetchone()[0]
            db.execute("INSERT INTO transitions VALUES (?,?,?,?,?,?)",
                       (self.id, seq, transition.source.value, transition.target.value,
                        transition.reason, transition.at))
            db.execute("UPDATE jobs SET state=?, updated=? WHERE id=?",
                       (transition.target.value, transition.at, self.id))
        log.info("job %s: %s -> %s (%s)", self.id, transition.source.value, transition.target.value,
                 transition.reason)
        return transition

    def history(self) -> list[dict]:
        rows = self.store.query("SELECT * FROM transitions WHERE job=? ORDER BY seq", (self.id,))
        # states are shown by their names of today (an older job recorded ``merging``)
        return [{"from": _state_name(r["source"]), "to": _state_name(r["target"]), "reason": r["reason"],
                 "at": r["at"]} for r in rows]

    def last_fault_reason(self) -> str | None:
        rows = self.store.query("SELECT reason FROM transitions WHERE job=? AND target='fault' "
                                "ORDER BY seq DESC LIMIT 1", (self.id,))
        return rows[0]["reason"] if rows else None

    # --- ownership (which process is working on the job) ----------------------------------------
    def claim(self, pid: int | None = None) -> None:
        """Record that process ``pid`` (this one by default) works on the job; refuse if another does."""
        pid = os.getpid() if pid is None else pid
        with self.store.transaction() as db:
            row = db.execute("SELECT owner_pid, owner_start FROM jobs WHERE id=?", (self.id,)).fetchone()
            other = row["owner_pid"]
            if other and other != pid and process_alive(other, row["owner_start"]):
                raise JobStateError(f"job {self.id} is being worked on by process {other}",
                                    hint=f"wait for it, or `rig abort {self.id}`")
            db.execute("UPDATE jobs SET owner_pid=?, owner_start=? WHERE id=?",
                       (pid, process_start_token(pid), self.id))

    def release(self) -> None:
        with self.store.transaction() as db:
            db.execute("UPDATE jobs SET owner_pid=NULL, owner_start=NULL WHERE id=? AND owner_pid=?",
                       (self.id, os.getpid()))

    def owner(self) -> int | None:
        """The pid of the live process working on the job, or None."""
        row = self._row()
        return row["owner_pid"] if process_alive(row["owner_pid"], row["owner_start"]) else None

    # --- stages ---------------------------------------------------------------------------------
    def stage_started(self, stage: str, params: dict) -> None:
        """Record that ``stage`` starts with ``params``; its old artifacts stop counting."""
        _check_stage(stage)
        with self.store.transaction() as db:
            db.execute("DELETE FROM artifacts WHERE job=? AND stage=?", (self.id, stage))
            db.execute("INSERT OR REPLACE INTO stages (job, stage, status, params, started) "
                       "VALUES (?,?,?,?,?)", (self.id, stage, "running", canonical_json(params), time.time()))

    def stage_finished(self, stage: str, *, artifacts, summary: dict | None = None,
                       seconds: float | None = None) -> None:
        """Record that ``stage`` finished: its artifacts (paths in the job folder) with checksums.

        ``artifacts`` are files or folders (every file below a folder is recorded, except
        temporary files of interrupted writes).
        """
        _check_stage(stage)
        files = self._expand(artifacts)
        sums = [(rel, file_sha256(self.dir / rel), (self.dir / rel).stat().st_size) for rel in files]
        now = time.time()
        with self.store.transaction() as db:
            row = db.execute("SELECT started FROM stages WHERE job=? AND stage=?", (self.id, stage)).fetchone()
            if row is None:
                raise JobStateError(f"stage {stage} finished but was never started")
            elapsed = seconds if seconds is not None else now - row["started"]
            db.execute("DELETE FROM artifacts WHERE job=? AND stage=?", (self.id, stage))
            db.executemany("INSERT OR REPLACE INTO artifacts VALUES (?,?,?,?,?)",
                           [(self.id, stage, rel, digest, size) for rel, digest, size in sums])
            db.execute("UPDATE stages SET status='done', finished=?, seconds=?, summary=?, error=NULL "
                       "WHERE job=? AND stage=?",
                       (now, elapsed, canonical_json(summary or {}), self.id, stage))

    def stage_failed(self, stage: str, error: str) -> None:
        with self.store.transaction() as db:
            db.execute("UPDATE stages SET status='failed', finished=?, error=? WHERE job=? AND stage=?",
                       (time.time(), error, self.id, stage))

    def invalidate(self, stages) -> None:
        """Forget the records of ``stages`` (the artifacts stay on disk until re-made)."""
        stages = list(stages)
        with self.store.transaction() as db:
            for stage in stages:
                db.execute("DELETE FROM stages WHERE job=? AND stage=?", (self.id, stage))
                db.execute("DELETE FROM artifacts WHERE job=? AND stage=?", (self.id, stage))
                db.execute("DELETE FROM notes WHERE job=? AND key LIKE ?", (self.id, f"{stage}.%"))
                if stage == "cut":
                    db.execute("DELETE FROM gcode WHERE job=?", (self.id,))

    def stage(self, stage: str) -> dict | None:
        """The record of ``stage``: status, params, started, finished, seconds, summary, error."""
        rows = self.store.query("SELECT * FROM stages WHERE job=? AND stage=?", (self.id, stage))
        if not rows:
            return None
        r = rows[0]
        return {"stage": stage, "status": r["status"], "params": json.loads(r["params"]),
                "started": r["started"], "finished": r["finished"], "seconds": r["seconds"],
                "summary": json.loads(r["summary"]) if r["summary"] else None, "error": r["error"]}

    def artifacts(self, stage: str | None = None) -> dict[str, dict]:
        """``{relpath: {"stage", "sha256", "bytes"}}`` of the recorded artifacts."""
        sql, args = "SELECT * FROM artifacts WHERE job=?", [self.id]
        if stage is not None:
            sql += " AND stage=?"
            args.append(stage)
        return {r["path"]: {"stage": r["stage"], "sha256": r["sha256"], "bytes": r["bytes"]}
                for r in self.store.query(sql + " ORDER BY path", args)}

    def verify(self, stage: str) -> list[str]:
        """Return what is wrong with ``stage``'s recorded artifacts (missing or changed); [] if intact."""
        problems = []
        recorded = self.artifacts(stage)
        if not recorded:
            return [f"{stage} recorded no artifacts"]
        for rel, info in recorded.items():
            path = self.dir / rel
            if not path.is_file():
                problems.append(f"{rel} is missing")
            elif path.stat().st_size != info["bytes"] or file_sha256(path) != info["sha256"]:
                problems.append(f"{rel} has changed since {stage} wrote it")
        return problems

    def stage_complete(self, stage: str, params: dict | None = None) -> tuple[bool, str]:
        """Is ``stage`` done with these ``params`` and are its artifacts intact? ``(ok, why)``."""
        record = self.stage(stage)
        if record is None:
            return False, "not run yet"
        if record["status"] != "done":
            return False, f"last run {record['status']}"
        if params is not None and canonical_json(params) != canonical_json(record["params"]):
            return False, "parameters changed"
        problems = self.verify(stage)
        if problems:
            return False, "; ".join(problems[:3]) + (" ..." if len(problems) > 3 else "")
        return True, "done, artifacts match their checksums"

    def _expand(self, artifacts) -> list[str]:
        files = []
        for item in artifacts:
            path = Path(item)
            path = path if path.is_absolute() else self.dir / path
            if path.is_dir():
                found = sorted(p for p in path.rglob("*") if p.is_file() and ".tmp-" not in p.name)
            elif path.is_file():
                found = [path]
            else:
                raise JobStateError(f"artifact {item} does not exist", path=path)
            files.extend(str(p.resolve().relative_to(self.dir.resolve())) for p in found)
        return sorted(set(files))

    # --- notes a stage keeps for its next run -------------------------------------------------
    def set_note(self, key: str, value) -> None:
        """Keep ``value`` (JSON) under ``key`` (``STAGE.what``) for the stage's next run; None forgets it.

        A cut keeps the last lost connection here: whether the controller may still have been
        moving decides the line it resumes from. Forgetting the stage's records forgets its notes.
        """
        with self.store.transaction() as db:
            if value is None:
                db.execute("DELETE FROM notes WHERE job=? AND key=?", (self.id, key))
            else:
                db.execute("INSERT OR REPLACE INTO notes VALUES (?,?,?,?)",
                           (self.id, key, canonical_json(value), time.time()))

    def note(self, key: str):
        """The value kept under ``key``, or None."""
        rows = self.store.query("SELECT value FROM notes WHERE job=? AND key=?", (self.id, key))
        return json.loads(rows[0]["value"]) if rows else None

    # --- G-code streaming progress --------------------------------------------------------------
    def gcode_files(self, files) -> None:
        """Register the G-code files of the cut (relative paths and line counts), keeping progress."""
        with self.store.transaction() as db:
            for position, (rel, lines) in enumerate(files):
                db.execute("INSERT INTO gcode (job, file, position, lines) VALUES (?,?,?,?) "
                           "ON CONFLICT (job, file) DO UPDATE SET position=excluded.position, "
                           "lines=excluded.lines", (self.id, rel, position, lines))

    def line_sent(self, file: str, line: int) -> None:
        """Record that ``line`` of ``file`` is about to be (or was) sent: call BEFORE writing it."""
        with self.store.transaction() as db:
            db.execute("UPDATE gcode SET last_sent=MAX(last_sent, ?), at=? WHERE job=? AND file=?",
                       (line, time.time(), self.id, file))

    def line_acked(self, file: str, line: int) -> None:
        with self.store.transaction() as db:
            db.execute("UPDATE gcode SET last_acked=MAX(last_acked, ?), at=? WHERE job=? AND file=?",
                       (line, time.time(), self.id, file))

    def file_done(self, file: str) -> None:
        with self.store.transaction() as db:
            db.execute("UPDATE gcode SET done=1, last_acked=lines, last_sent=MAX(last_sent, lines) "
                       "WHERE job=? AND file=?", (self.id, file))

    def gcode_progress(self) -> list[dict]:
        rows = self.store.query("SELECT * FROM gcode WHERE job=? ORDER BY position", (self.id,))
        return [{"file": r["file"], "lines": r["lines"], "last_sent": r["last_sent"],
                 "last_acked": r["last_acked"], "done": bool(r["done"]), "at": r["at"]} for r in rows]

    # --- the status everyone reads --------------------------------------------------------------
    def status(self, plan=None) -> dict:
        """The job's status as the stable ``rig status --json`` schema (docs/STATION.md).

        ``plan``: the stages the job runs (others show as ``not_planned``); all when None.
        """
        row = self._row()
        stages = []
        for name in STAGES:
            record = self.stage(name)
            idle = "pending" if plan is None or name in plan else "not_planned"
            stages.append({
                "stage": name,
                "state": STAGE_STATE[name].value,
                "status": record["status"] if record else idle,
                "seconds": record["seconds"] if record else None,
                "started": record["started"] if record else None,
                "finished": record["finished"] if record else None,
                "params": record["params"] if record else None,
                "artifacts": len(self.artifacts(name)) if record else 0,
                "error": record["error"] if record else None,
            })
        state = State(row["state"])
        return {
            "schema": "leafweave.job-status/1",
            "job": self.id,
            "dir": str(self.dir),
            "state": state.value,
            "fault": self.last_fault_reason() if state is State.FAULT else None,
            "owner_pid": self.owner(),
            "created": row["created"],
            "updated": row["updated"],
            "params": json.loads(row["params"]),
            "stages": stages,
            "cut": self.gcode_progress(),
            "history": self.history(),
        }


def _state_name(value: str) -> str:
    return RENAMED_STATES.get(value, value)


def _check_stage(stage: str) -> None:
    if stage not in STAGES:
        raise JobStateError(f"unknown stage {stage!r}", hint="stages are: " + ", ".join(STAGES))
