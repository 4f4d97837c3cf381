"""Batch jobs: persisted in SQLite, claimed under a lease, run on a local process pool or Dask.

Durability
----------
A job row holds the request, its expanded list of cases (SI) and its state. Each finished case
writes one row of ``results`` keyed by ``(job_id, idx)`` with ``INSERT OR IGNORE`` and bumps the
job's counters in the same transaction, so a case's row is written exactly once even if a case
runs again after a crash. The database runs in WAL mode (readers never wait for the writer).

Leases
------
Several servers may share one data dir (two servers on one host differing only in ``--port``
find the same per-user folder). A server takes a job in one ``BEGIN IMMEDIATE`` transaction: the
job's ``owner`` becomes the server's id (one per runner, so per process) and ``lease_until`` the
time the lease runs out (``job_lease_s``). A thread renews the leases the server holds every
third of that; a server writes a job's rows only while it owns the job (checked in the
transaction of the write). Another server takes a job over only once its lease has run out (its
owner was killed, or lost the disk): it then runs only the cases that have no row yet. A server
that stops cleanly gives its job back at once. Nothing is locked: a second server on the same
database starts and serves, and runs the jobs the first one does not hold.

Kinds and priority
------------------
:data:`KINDS` is the registry of job kinds. A *cases* kind (``sweep``, ``monte_carlo``,
``cases``) is a list of cases run in batches on the executor; after a restart it resumes case by
case. A *single* kind is one computation, ``run(spec, progress) -> JSON result``, stored as one
result row; after a restart it starts again from the beginning and its state says so
(``note``). Each job has a priority, ``interactive`` or ``batch`` (the default): the runner takes
interactive jobs first, and a batch job gives way between its batches (it finishes the batches
in flight, goes back to ``queued`` with its rows kept, and resumes after).

Execution
---------
One runner thread takes one job at a time and keeps a bounded number of cases in flight on the
executor: a ``ProcessPoolExecutor`` (spawned processes: the server has threads, so no fork; built
by :func:`model.batch.process_pool`, the helper the CLI and the report use too) by default, or a
``distributed.Client`` when ``APU_SERVO_DASK_SCHEDULER`` is set. Cases go to the workers in
batches (:func:`model.batch.batch_size`, :func:`model.batch.run_cases`: a case costs about a
millisecond on the compiled path, so one task per case would be mostly overhead), the same batch
shape as :func:`model.sweeps.run_study`; each batch's rows are written in one transaction, still
one row per case. A broken local pool (a worker killed) is rebuilt and the unfinished cases are
submitted again; Dask retries a case whose worker died. The runner never touches the event loop:
routes read the database.

Retention
---------
With ``job_retention_days`` or ``job_retention_count`` set, the runner removes finished jobs
(``done``, ``failed``, ``cancelled``) past the age or beyond the newest count, with their
results, when it starts and then once a minute. Active jobs are never removed.
"""

from __future__ import annotations

import json
import logging
import math
import os
import socket
import sqlite3
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

from model.batch import batch_size, batches, process_pool, run_cases
from model.stability import map_cases

from .schemas import JobPriority, JobState
from .serialize import jsonable
from .settings import Settings

log = logging.getLogger("apu_servo.jobs")

SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    request TEXT NOT NULL,
    base TEXT NOT NULL,
    scenario TEXT NOT NULL,
    hold TEXT NOT NULL,
    with_series INTEGER NOT NULL,
    cases TEXT NOT NULL,
    state TEXT NOT NULL,
    total INTEGER NOT NULL,
    done INTEGER NOT NULL DEFAULT 0,
    failed INTEGER NOT NULL DEFAULT 0,
    error TEXT,
    created REAL NOT NULL,
    started REAL,
    finished REAL
);
CREATE TABLE IF NOT EXISTS results (
    job_id TEXT NOT NULL REFERENCES jobs(id),
    idx INTEGER NOT NULL,
    ok INTEGER NOT NULL,
    row TEXT NOT NULL,
    PRIMARY KEY (job_id, idx)
);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state, created);
"""

# columns added by schema version 2 (leases, priority, the note), added to a version-1 file in place
COLUMNS_V2 = {
    "priority": "INTEGER NOT NULL DEFAULT 1",
    "owner": "TEXT",
    "lease_until": "REAL NOT NULL DEFAULT 0",
    "note": "TEXT",
}
INDEXES_V2 = """
CREATE INDEX IF NOT EXISTS jobs_claim ON jobs(state, priority, created);
CREATE INDEX IF NOT EXISTS jobs_created ON jobs(created);
"""

STATES: tuple[str, ...] = get_args(JobState)
ACTIVE = ("queued", "running")
FINISHED = tuple(s for s in STATES if s not in ACTIVE)
PRIORITIES = {name: rank for rank, name in enumerate(get_args(JobPriority))}  # lower runs first
PRIORITY_NAMES = {v: k for k, v in PRIORITIES.items()}
RETENTION_EVERY_S = 60.0
RESUMED = "resumed after a server restart: {done} of {total} cases were done"
RESTARTED = "restarted after a server restart: a single computation starts again from the beginning"

SCHEMA_VERSION = 2  # PRAGMA user_version of a job database this code wrote

Progress = Callable[[int, int], None]
"""``progress(done, total)``: how far a single computation is, in its own units (iterations,
points); raises :class:`JobInterrupted` when the job is cancelled or the server stops."""


class JobInterrupted(Exception):
    """Raised from a progress callback: the job was cancelled, its lease lost or the server stops."""


@dataclass(frozen=True)
class JobKind:
    """One kind of job.

    ``mode="cases"``: the job is a list of cases (``cases`` of :meth:`JobStore.create`), run in
    batches by ``run`` (:func:`model.batch.run_cases` when None; another function must have its
    signature, ``(base, cases, scenario, hold, with_series) -> rows``, e.g. a stability map's
    :func:`model.stability.map_cases`, which classifies each case); it resumes case by case after
    a restart.
    ``mode="single"``: the job is one computation, ``run(spec, progress) -> result`` (``spec``
    is the job's ``request``, ``result`` JSON), run in the server's runner thread; its result is
    stored as one row (``{"case": 0, "ok": true, "result": ...}``) and after a restart it runs
    again from the beginning, with :data:`RESTARTED` as the job's ``note``.
    """

    name: str
    mode: Literal["cases", "single"] = "cases"
    run: Callable[..., Any] | None = None


KINDS: dict[str, JobKind] = {k: JobKind(k) for k in ("sweep", "monte_carlo", "cases")}
KINDS["stability_map"] = JobKind("stability_map", "cases", map_cases)


def register(kind: JobKind) -> None:
    """Add a job kind (or replace one of the same name): the runner takes jobs of known kinds only."""
    if kind.mode == "single" and kind.run is None:
        raise ValueError(f"the single-computation kind {kind.name!r} needs a run(spec, progress)")
    KINDS[kind.name] = kind


def server_id() -> str:
    """A new id for a runner: host, process and a random part (two apps in one process differ)."""
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


class StoreUnavailable(RuntimeError):
    """The job database cannot be used (a read-only or missing data dir, a damaged or foreign
    file, a failing disk); the message says why. Jobs answer 503 with it; the rest serves."""


def _in(values: tuple[str, ...] | list[str]) -> str:
    return ",".join("?" * len(values))


SUMMARY = (
    "id, kind, state, priority, owner, lease_until, note, total, done, failed, error, "
    "created, started, finished"
)


class JobStore:
    """The job database. Short-lived connections, one transaction per write.

    Opening checks the file before anything is written: a file that is empty, fails SQLite's
    ``quick_check`` or holds another schema is moved aside (``<name>.damaged-<time>``, logged
    with both paths) and :class:`StoreUnavailable` is raised: a damaged store is never emptied
    silently. A version-1 file (before leases) gets the new columns in place.

    ``owner`` is the id of the server using the store (:func:`server_id`): the writes of a
    running job's progress check in their own transaction that this server still holds it.
    """

    def __init__(self, path: Path, owner: str | None = None) -> None:
        self.path = Path(path)
        self.owner = owner
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            problem = self._damage()
            if problem is not None:
                self._quarantine(problem)
            with self._connect() as db:
                db.execute("PRAGMA journal_mode=WAL")
            with self.transaction() as db:
                for stmt in SCHEMA.split(";"):
                    if stmt.strip():
                        db.execute(stmt)
                have = {r[1] for r in db.execute("PRAGMA table_info(jobs)")}
                for col, decl in COLUMNS_V2.items():
                    if col not in have:
                        db.execute(f"ALTER TABLE jobs ADD COLUMN {col} {decl}")
                for stmt in INDEXES_V2.split(";"):
                    if stmt.strip():
                        db.execute(stmt)
                db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        except (sqlite3.Error, OSError) as exc:
            raise StoreUnavailable(f"the job database {self.path} cannot be opened: {exc}") from None

    def _damage(self) -> str | None:
        """Why an existing database file cannot be used as it is, or None (new, or sound)."""
        if not self.path.exists():
            return None
        if self.path.stat().st_size == 0:
            return "the file is empty (0 bytes)"
        try:
            with self._connect() as db:
                check = db.execute("PRAGMA quick_check").fetchone()[0]
                if check != "ok":
                    return f"SQLite's quick_check says: {check}"
                tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
                version = db.execute("PRAGMA user_version").fetchone()[0]
        except sqlite3.DatabaseError as exc:
            return f"it is not a readable SQLite database: {exc}"
        if tables and not {"jobs", "results"} <= tables:
            return f"it holds other tables ({', '.join(sorted(tables))}), not a job store"
        if version > SCHEMA_VERSION:
            return f"its schema version {version} is newer than this server's {SCHEMA_VERSION}"
        return None

    def _quarantine(self, problem: str) -> None:
        aside = self.path.with_name(f"{self.path.name}.damaged-{time.strftime('%Y%m%dT%H%M%S')}")
        for suffix in ("", "-wal", "-shm"):
            src = Path(str(self.path) + suffix)
            if src.exists():
                src.rename(Path(str(aside) + suffix))
        log.error("job database %s is damaged (%s): moved aside to %s", self.path, problem, aside)
        raise StoreUnavailable(f"the job database was damaged ({problem}) and is kept aside at {aside}")

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        try:
            db.execute("PRAGMA busy_timeout=30000")
            db.execute("PRAGMA synchronous=NORMAL")
            db.row_factory = sqlite3.Row
            yield db
        finally:
            db.close()

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        with self._connect() as db:
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
            except BaseException:
                db.execute("ROLLBACK")
                raise
            db.execute("COMMIT")

    # --- creating and reading ---
    def create(
        self,
        kind: str,
        request: dict[str, Any],
        base: dict[str, Any] | None = None,
        scenario: dict[str, Any] | None = None,
        hold: list[str] | None = None,
        with_series: bool = False,
        cases: list[dict[str, Any]] | None = None,
        *,
        priority: str = "batch",
    ) -> str:
        """A new queued job; its id. A single-computation kind has no cases (``request`` is its spec)."""
        job_id = uuid.uuid4().hex[:16]
        cases = cases or []
        total = len(cases) if KINDS.get(kind, JobKind(kind)).mode == "cases" else 1
        with self.transaction() as db:
            db.execute(
                "INSERT INTO jobs (id, kind, request, base, scenario, hold, with_series, cases, state, "
                "total, created, priority) VALUES (?, ?, ?, ?, ?, ?, ?, ?, 'queued', ?, ?, ?)",
                (
                    job_id,
                    kind,
                    json.dumps(jsonable(request)),
                    json.dumps(jsonable(base or {})),
                    json.dumps(jsonable(scenario or {})),
                    json.dumps(hold or []),
                    int(with_series),
                    json.dumps(jsonable(cases)),
                    total,
                    time.time(),
                    PRIORITIES[priority],
                ),
            )
        return job_id

    @staticmethod
    def _summary(row: sqlite3.Row) -> dict[str, Any]:
        job = dict(row)
        job["priority"] = PRIORITY_NAMES.get(job["priority"], "batch")
        if job["state"] not in ACTIVE or job["lease_until"] < time.time():
            job["owner"] = None  # a lease that ran out holds nothing
        return job

    def get(self, job_id: str) -> dict[str, Any] | None:
        with self._connect() as db:
            row = db.execute(f"SELECT {SUMMARY} FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return self._summary(row) if row else None

    def list_jobs(
        self, states: list[str] | None = None, limit: int = 50, offset: int = 0
    ) -> tuple[int, list[dict[str, Any]]]:
        """Jobs newest first (optionally of some states only): the number that match, one page."""
        where, args = ("", []) if not states else (f" WHERE state IN ({_in(states)})", list(states))
        with self._connect() as db:
            total = db.execute("SELECT COUNT(*) FROM jobs" + where, args).fetchone()[0]
            rows = db.execute(
                f"SELECT {SUMMARY} FROM jobs{where} ORDER BY created DESC, id LIMIT ? OFFSET ?",
                [*args, limit, offset],
            ).fetchall()
        return total, [self._summary(r) for r in rows]

    def load(self, job_id: str) -> dict[str, Any] | None:
        """Everything the runner needs, with the indices of the cases already done."""
        with self._connect() as db:
            row = db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
            if row is None:
                return None
            done = {r[0] for r in db.execute("SELECT idx FROM results WHERE job_id = ?", (job_id,))}
        job = dict(row)
        for k in ("request", "base", "scenario", "hold", "cases"):
            job[k] = json.loads(job[k])
        job["done_idx"] = done
        return job

    def rows(self, job_id: str, with_series: bool = False) -> list[dict[str, Any]]:
        with self._connect() as db:
            out = []
            for (text,) in db.execute("SELECT row FROM results WHERE job_id = ? ORDER BY idx", (job_id,)):
                r = json.loads(text)
                if not with_series:
                    r.pop("series", None)
                out.append(r)
        return out

    def counts(self) -> dict[str, int]:
        with self._connect() as db:
            return {s: n for s, n in db.execute("SELECT state, COUNT(*) FROM jobs GROUP BY state")}

    # --- leases ---
    def _claimable(self, kinds: list[str]) -> tuple[str, list[Any]]:
        """The WHERE clause of the jobs this server may take: active, of a kind it knows, held by
        nobody (or by this server), or held under a lease that has run out."""
        return (
            f"state IN ('queued', 'running') AND kind IN ({_in(kinds)}) "
            "AND (owner IS NULL OR owner = ? OR lease_until < ?)",
            [*kinds, self.owner, time.time()],
        )

    def claim(self, lease_s: float, kinds: list[str]) -> dict[str, Any] | None:
        """Take the next job (interactive first, then oldest first) under a lease, in one
        transaction; the job as :meth:`load` gives it, with ``interrupted``: it was running when
        its last holder stopped (a crash, a kill, a shutdown), so this is a restart."""
        if not kinds:
            return None
        where, args = self._claimable(kinds)
        now = time.time()
        with self.transaction() as db:
            row = db.execute(
                f"SELECT id, state, kind, done, total, owner FROM jobs WHERE {where} "
                "ORDER BY priority, created LIMIT 1",
                args,
            ).fetchone()
            if row is None:
                return None
            # running, and not by this server (which takes its own job again after a storage error)
            job_id, interrupted = row["id"], row["state"] == "running" and row["owner"] != self.owner
            single = KINDS[row["kind"]].mode == "single"
            note = None
            if interrupted:
                note = RESTARTED if single else RESUMED.format(done=row["done"], total=row["total"])
            db.execute(
                "UPDATE jobs SET owner = ?, lease_until = ?, state = 'running', "
                "started = COALESCE(started, ?), note = COALESCE(?, note), "
                "done = CASE WHEN ? THEN 0 ELSE done END WHERE id = ?",
                (self.owner, now + lease_s, now, note, int(interrupted and single), job_id),
            )
        job = self.load(job_id)
        if job is not None:
            job["interrupted"] = interrupted
        return job

    def renew(self, job_id: str, lease_s: float) -> bool:
        """Extend this server's lease on a job; False if another server holds it now, or it ended."""
        with self.transaction() as db:
            cur = db.execute(
                "UPDATE jobs SET lease_until = ? "
                "WHERE id = ? AND owner = ? AND state IN ('queued', 'running')",
                (time.time() + lease_s, job_id, self.owner),
            )
            return cur.rowcount == 1

    def release(self, job_id: str, *, requeue: bool = False) -> None:
        """Give a job back at once (the lease ends now). ``requeue``: it gave way to an interactive
        job and waits its turn as ``queued``; else it stays ``running``: it was interrupted."""
        with self.transaction() as db:
            db.execute(
                "UPDATE jobs SET owner = NULL, lease_until = 0, "
                "state = CASE WHEN ? AND state = 'running' THEN 'queued' ELSE state END "
                "WHERE id = ? AND owner = ?",
                (int(requeue), job_id, self.owner),
            )

    def waiting_ahead(self, priority: int, kinds: list[str]) -> bool:
        """Whether a job of a higher priority than ``priority`` waits that this server could take."""
        if not kinds:
            return False
        where, args = self._claimable(kinds)
        with self._connect() as db:
            row = db.execute(f"SELECT 1 FROM jobs WHERE {where} AND priority < ? LIMIT 1", [*args, priority])
            return row.fetchone() is not None

    def _mine(self, db: sqlite3.Connection, job_id: str) -> bool:
        """In a transaction: the job is active and held by this server (any holder if no owner)."""
        row = db.execute("SELECT state, owner FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return row is not None and row[0] in ACTIVE and (self.owner is None or row[1] == self.owner)

    # --- progress and the end of a job ---
    def set_state(
        self, job_id: str, state: str, *, error: str | None = None, only_if_active: bool = True
    ) -> bool:
        """Set a job's state (a finished state ends its lease). Anyone may cancel; the state a
        run ends with (``done``, ``failed``) is written only by the server that holds the job."""
        now = time.time()
        with self.transaction() as db:
            if state in ("done", "failed") and not self._mine(db, job_id):
                return False
            cond = " AND state IN ('queued', 'running')" if only_if_active else ""
            cur = db.execute(
                "UPDATE jobs SET state = ?, error = COALESCE(?, error), "
                "started = CASE WHEN ? = 'running' THEN COALESCE(started, ?) ELSE started END, "
                "finished = CASE WHEN ? IN ('done', 'failed', 'cancelled') THEN ? ELSE finished END, "
                "owner = CASE WHEN ? IN ('done', 'failed', 'cancelled') THEN NULL ELSE owner END "
                "WHERE id = ?" + cond,
                (state, error, state, now, state, now, state, job_id),
            )
            return cur.rowcount == 1

    def record(self, job_id: str, idx: int, row: dict[str, Any]) -> bool:
        """Write a case's row once; returns False if it was already there."""
        return self.record_many(job_id, [(idx, row)]) == 1

    def record_many(self, job_id: str, rows: list[tuple[int, dict[str, Any]]]) -> int:
        """Write the rows of several cases in one transaction, each once; returns how many were new.

        Nothing is written to a job that is no longer active, or that another server holds now:
        once a cancel has answered, or a lease was taken over, a batch still in flight lands
        nowhere (the state and the owner are read in the same transaction as the writes).
        """
        new = failed = 0
        with self.transaction() as db:
            if not self._mine(db, job_id):
                return 0
            for idx, row in rows:
                ok = bool(row.get("ok"))
                cur = db.execute(
                    "INSERT OR IGNORE INTO results (job_id, idx, ok, row) VALUES (?, ?, ?, ?)",
                    (job_id, idx, int(ok), json.dumps(jsonable(row))),
                )
                if cur.rowcount == 1:
                    new += 1
                    failed += int(not ok)
            db.execute(
                "UPDATE jobs SET done = done + ?, failed = failed + ? WHERE id = ?", (new, failed, job_id)
            )
        return new

    def set_progress(self, job_id: str, done: int, total: int) -> bool:
        """A single computation's progress (its own units); False if the job is not ours any more."""
        with self.transaction() as db:
            if not self._mine(db, job_id):
                return False
            db.execute("UPDATE jobs SET done = ?, total = ? WHERE id = ?", (done, max(total, 1), job_id))
            return True

    def finish_single(self, job_id: str, result: Any) -> bool:
        """Store a single computation's result as its one row, and mark the job done."""
        row = {"case": 0, "ok": True, "result": result}
        with self.transaction() as db:
            if not self._mine(db, job_id):
                return False
            db.execute(
                "INSERT OR REPLACE INTO results (job_id, idx, ok, row) VALUES (?, 0, 1, ?)",
                (job_id, json.dumps(jsonable(row))),
            )
            db.execute(
                "UPDATE jobs SET state = 'done', done = total, finished = ?, owner = NULL WHERE id = ?",
                (time.time(), job_id),
            )
        return True

    # --- retention ---
    def purge(self, days: float | None, count: int | None) -> int:
        """Remove finished jobs older than ``days`` or beyond the newest ``count``, with their
        results; the number removed. Active jobs are never removed."""
        if days is None and count is None:
            return 0
        conds, args = [], []
        if days is not None:
            conds.append("COALESCE(finished, created) < ?")
            args.append(time.time() - days * 86400.0)
        if count is not None:
            conds.append(
                "id NOT IN (SELECT id FROM jobs WHERE state IN ('done', 'failed', 'cancelled') "
                "ORDER BY COALESCE(finished, created) DESC, id LIMIT ?)"
            )
            args.append(count)
        where = f"state IN ('done', 'failed', 'cancelled') AND ({' OR '.join(conds)})"
        with self.transaction() as db:
            ids = [r[0] for r in db.execute(f"SELECT id FROM jobs WHERE {where}", args)]
            for a in range(0, len(ids), 500):
                chunk = ids[a : a + 500]
                db.execute(f"DELETE FROM results WHERE job_id IN ({_in(chunk)})", chunk)
                db.execute(f"DELETE FROM jobs WHERE id IN ({_in(chunk)})", chunk)
        if ids:
            log.info("job retention: removed %d finished jobs and their results", len(ids))
        return len(ids)


def _watch_parent(parent: int) -> None:
    """Worker initialiser: exit when the server is gone (even after a kill -9 of the server)."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=watch, daemon=True).start()


class _LocalPool:
    """A process pool that is rebuilt when a worker dies."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.pool: ProcessPoolExecutor | None = None

    def get(self) -> ProcessPoolExecutor:
        if self.pool is None:
            self.pool = process_pool(
                self.workers, spawn=True, initializer=_watch_parent, initargs=(os.getpid(),)
            )
        return self.pool

    def submit(self, *args: Any) -> Future[Any]:
        return self.get().submit(*args)

    def broken(self) -> None:
        self.close()

    def close(self) -> None:
        """Stop now: a case in progress is dropped (it has no row, so it runs again on resume)."""
        if self.pool is None:
            return
        procs = list(getattr(self.pool, "_processes", {}).values())  # no public handle on them
        self.pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            if proc.is_alive():
                proc.terminate()
        for proc in procs:
            proc.join(5)
        self.pool = None

    @property
    def slots(self) -> int:
        return self.workers


class _DaskPool:
    """Cases as Dask tasks on the scheduler at ``address`` (retried if their worker dies)."""

    def __init__(self, address: str) -> None:
        from distributed import Client

        self.client = Client(address, set_as_default=False, timeout=30)

    def submit(self, *args: Any) -> Any:
        return self.client.submit(*args, pure=False, retries=3)

    def broken(self) -> None:
        pass

    def close(self) -> None:
        self.client.close()

    @property
    def slots(self) -> int:
        try:
            return max(1, sum(self.client.nthreads().values()))
        except Exception:
            return 2


def _wait_any(futs: set[Any], timeout: float) -> tuple[set[Any], set[Any]]:
    """The futures that finished within ``timeout`` (local futures, or Dask's, which are polled)."""
    if futs and all(isinstance(f, Future) for f in futs):
        done, rest = wait(futs, timeout=timeout, return_when=FIRST_COMPLETED)
        return set(done), set(rest)
    deadline = time.monotonic() + timeout
    while True:
        done = {f for f in futs if f.done()}
        if done or time.monotonic() >= deadline:
            return done, futs - done
        time.sleep(0.02)


class _Lease:
    """The leases a runner holds, renewed by a thread every third of their length."""

    def __init__(self, store: JobStore, lease_s: float) -> None:
        self.store, self.lease_s = store, lease_s
        self.held: set[str] = set()
        self.lost: set[str] = set()  # jobs another server took over (or that ended elsewhere)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="apu-servo-job-lease", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10)
        for job_id in list(self.held):
            try:
                self.store.release(job_id)  # a clean stop gives the job back at once
            except sqlite3.Error as exc:
                log.warning(
                    "job %s: the lease could not be given back (%s): it runs out by itself", job_id, exc
                )
        self.held.clear()

    def hold(self, job_id: str) -> None:
        with self._lock:
            self.held.add(job_id)
            self.lost.discard(job_id)

    def drop(self, job_id: str) -> None:
        with self._lock:
            self.held.discard(job_id)

    def _loop(self) -> None:
        while not self._stop.wait(self.lease_s / 3):
            with self._lock:
                jobs = list(self.held)
            for job_id in jobs:
                try:
                    if not self.store.renew(job_id, self.lease_s):
                        with self._lock:
                            self.lost.add(job_id)
                except sqlite3.Error as exc:  # the runner's own loop reports the store's state
                    log.warning("job %s: the lease could not be renewed: %s", job_id, exc)


class JobRunner:
    """Runs the active jobs of a :class:`JobStore`, one at a time, in a thread, each under a lease."""

    def __init__(self, settings: Settings, store: JobStore | None = None) -> None:
        self.settings = settings
        self.id = server_id()
        self.unavailable: str | None = None  # why there is no job store (the jobs routes say it)
        self.degraded: str | None = None  # the last storage error while the store cannot write
        try:
            self.store = store or JobStore(settings.job_db_path, owner=self.id)
        except StoreUnavailable as exc:
            log.error("jobs are unavailable: %s", exc)
            self.unavailable = str(exc)
        self.cases_run = 0  # cases this runner sent to its executor (the tests count double work)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._cancelled: set[str] = set()
        self._thread: threading.Thread | None = None
        self._pool: _LocalPool | _DaskPool | None = None
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {}
        self._counts_at = -math.inf
        self._purged_at = -math.inf
        self._lease: _Lease | None = None

    # --- lifecycle ---
    def start(self) -> None:
        if self.unavailable is not None:
            return
        self._lease = _Lease(self.store, self.settings.job_lease_s)
        self._lease.start()
        self._thread = threading.Thread(target=self._loop, name="apu-servo-jobs", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
        if self._lease is not None:
            self._lease.stop()
        with self._lock:
            if self._pool is not None:
                self._pool.close()
                self._pool = None

    def wake(self) -> None:
        self._wake.set()

    def cancel(self, job_id: str) -> bool:
        changed = self.store.set_state(job_id, "cancelled")
        if changed:
            self._cancelled.add(job_id)
            self._wake.set()
        return changed

    def counts(self) -> dict[str, int]:
        """Jobs by state, read at most once a second (health asks on the event loop)."""
        now = time.monotonic()
        if self.unavailable is None and now - self._counts_at > 1.0:
            self._counts_at = now
            try:
                self._counts = self.store.counts()
            except sqlite3.Error as exc:
                self.degraded = f"the job store cannot be read: {exc}"
        return self._counts

    def status(self) -> str | None:
        """Why jobs are not working now (unavailable, or degraded by a storage error), or None."""
        return self.unavailable or self.degraded

    # --- the loop ---
    def _executor(self) -> _LocalPool | _DaskPool:
        with self._lock:
            if self._pool is None:
                if self.settings.dask_scheduler:
                    self._pool = _DaskPool(self.settings.dask_scheduler)
                else:
                    self._pool = _LocalPool(self.settings.job_workers)
            return self._pool

    def _loop(self) -> None:
        """Run jobs until stopped; a storage error (disk full, a read-only remount, a damaged
        page) never ends the loop: health says 'degraded' with the reason, the loop waits and
        tries again, and the jobs go on by themselves once the store writes again."""
        backoff = 0.5
        while not self._stop.is_set():
            try:
                self._retain()
                self._step()
                self.degraded, backoff = None, 0.5
            except (sqlite3.Error, OSError) as exc:
                self.degraded = f"the job store cannot write: {type(exc).__name__}: {exc}"
                log.error("jobs: %s (retrying in %.1f s)", self.degraded, backoff)
                self._stop.wait(backoff)
                backoff = min(2 * backoff, 10.0)

    def _retain(self) -> None:
        """Apply the retention settings: when the runner starts, then once a minute."""
        now = time.monotonic()
        if now - self._purged_at >= RETENTION_EVERY_S:
            self.store.purge(self.settings.job_retention_days, self.settings.job_retention_count)
            self._purged_at = now

    def _step(self) -> None:
        job = self.store.claim(self.settings.job_lease_s, list(KINDS))
        if job is None:
            self._wake.wait(1.0)
            self._wake.clear()
            return
        job_id = job["id"]
        assert self._lease is not None
        self._lease.hold(job_id)
        if job["interrupted"]:
            log.info("job %s: taken over after its last server stopped (%s)", job_id, job.get("note"))
        try:
            kind = KINDS[job["kind"]]
            if kind.mode == "single":
                self._run_single(job, kind)
            else:
                self._run(job)
        except (sqlite3.Error, OSError):
            raise  # the store's fault, not the job's: the loop retries it
        except Exception as exc:  # the executor itself failed: mark the job, keep serving
            log.exception("job %s failed", job_id)
            if not self._stop.is_set():
                self.store.set_state(job_id, "failed", error=f"{type(exc).__name__}: {exc}")
        finally:
            self._lease.drop(job_id)

    def _gone(self, job_id: str) -> bool:
        """The job must stop here: the server stops, it was cancelled or another server holds it."""
        assert self._lease is not None
        if self._stop.is_set() or job_id in self._cancelled or job_id in self._lease.lost:
            return True
        job = self.store.get(job_id)
        return job is None or job["state"] == "cancelled"

    def _run_single(self, job: dict[str, Any], kind: JobKind) -> None:
        """One computation in this thread; its progress checks, at most every 0.2 s, that the job
        is still this server's to run."""
        job_id = job["id"]
        last = [-math.inf]

        def progress(done: int, total: int) -> None:
            now = time.monotonic()
            if now - last[0] < 0.2:
                return
            last[0] = now
            if self._gone(job_id) or not self.store.set_progress(job_id, int(done), int(total)):
                raise JobInterrupted(job_id)

        assert kind.run is not None
        try:
            result = kind.run(job["request"], progress)
        except JobInterrupted:
            if self._stop.is_set():
                self.store.release(job_id)  # it starts again from the beginning on the next start
            return
        self.cases_run += 1
        self.store.finish_single(job_id, result)

    def _run(self, job: dict[str, Any]) -> None:
        """A cases job, batch by batch, until done, stopped, cancelled, taken over, or until it
        gives way to an interactive job (it then goes back to the queue with its rows kept)."""
        job_id = job["id"]
        pending = [i for i in range(job["total"]) if i not in job["done_idx"]]
        pool = self._executor()
        window = max(2, 2 * pool.slots)
        size = self.settings.job_batch_cases or batch_size(len(pending), pool.slots)
        inflight: dict[Any, list[int]] = {}
        queue = batches(pending, size)[::-1]
        breaks = 0  # pool breaks since the last batch that finished
        give_way, checked = False, time.monotonic()
        while queue or inflight:
            if self._gone(job_id):
                for f in inflight:
                    f.cancel()
                return  # stopped: the job stays 'running' and resumes on the next start
            if not give_way and time.monotonic() - checked > 0.5:
                checked = time.monotonic()
                give_way = self.store.waiting_ahead(job["priority"], list(KINDS))
                if give_way:
                    queue.clear()  # finish the batches in flight, then make way
            while queue and len(inflight) < window:
                idx = queue.pop()
                inflight[self._submit(pool, job, idx)] = idx
            done, _ = _wait_any(set(inflight), timeout=0.5)
            for f in done:
                idx = inflight.pop(f)
                try:
                    rows = f.result()
                except BrokenProcessPool:
                    # a worker died: rebuild the pool and run every unfinished batch again, but
                    # not forever (workers that cannot even start would break it every time)
                    breaks += 1
                    pool.broken()
                    if breaks > 3:
                        raise RuntimeError("the job's worker processes keep dying") from None
                    queue.extend(inflight.values())
                    queue.append(idx)
                    inflight.clear()
                    break
                except Exception as exc:
                    err = f"{type(exc).__name__}: {exc}"
                    rows = [{**job["cases"][i], "ok": False, "error": err} for i in idx]
                breaks = 0
                for i, row in zip(idx, rows, strict=True):
                    row["case"] = i
                self.store.record_many(job_id, list(zip(idx, rows, strict=True)))
        if give_way:
            log.info("job %s gives way to an interactive job", job_id)
            self.store.release(job_id, requeue=True)
        else:
            self.store.set_state(job_id, "done")

    def _submit(self, pool: _LocalPool | _DaskPool, job: dict[str, Any], idx: list[int]) -> Any:
        self.cases_run += len(idx)
        cases = [job["cases"][i] for i in idx]
        run = KINDS[job["kind"]].run or run_cases
        return pool.submit(
            run, job["base"], cases, job["scenario"], tuple(job["hold"]), bool(job["with_series"])
        )
