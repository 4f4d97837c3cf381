"""Batch jobs: persisted in SQLite, run case by case on a local process pool or a Dask cluster.

Durability
----------
A job row holds the request, its expanded list of cases (SI) and its state. Each finished case
writes one row of ``results`` keyed by ``(job_id, idx)`` with ``INSERT OR IGNORE`` and bumps the
job's counters in the same transaction, so a case's row is written exactly once even if a case
runs again after a crash. The database runs in WAL mode (readers never wait for the writer).
On start the runner picks up every job left ``queued`` or ``running`` and runs only the cases
that have no row yet: a server stopped mid-job resumes it, loses no finished case and writes
none twice.

Execution
---------
One runner thread takes jobs in submission order and keeps a bounded number of cases in flight
on the executor: a ``ProcessPoolExecutor`` (spawned processes: the server has threads, so no
fork; built by :func:`model.batch.process_pool`, the helper the CLI and the report use too) by
default, or a ``distributed.Client`` when ``APU_SERVO_DASK_SCHEDULER`` is set. Cases go to the
workers in batches (:func:`model.batch.batch_size`, :func:`model.batch.run_cases`: a case costs
about a millisecond on the compiled path, so one task per case would be mostly overhead), the
same batch shape as :func:`model.sweeps.run_study`; each batch's rows are written
in one transaction, still one row per case. A broken local pool (a worker killed)
is rebuilt and the unfinished cases are submitted again; Dask retries a case whose worker died.
The runner never touches the event loop: routes read the database.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sqlite3
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from model.batch import batch_size, batches, process_pool, run_cases
from model.stability import map_cases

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

ACTIVE = ("queued", "running")


SCHEMA_VERSION = 1  # PRAGMA user_version of a job database this code wrote


class StoreUnavailable(RuntimeError):
    """The job database cannot be used (a read-only or missing data dir, a damaged or foreign
    file, a failing disk); the message says why. Jobs answer 503 with it; the rest serves."""


class JobStore:
    """The job database. Short-lived connections, one transaction per write.

    Opening checks the file before anything is written: a file that is empty, fails SQLite's
    ``quick_check`` or holds another schema is moved aside (``<name>.damaged-<time>``, logged
    with both paths) and :class:`StoreUnavailable` is raised: a damaged store is never emptied
    silently.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            problem = self._damage()
            if problem is not None:
                self._quarantine(problem)
            with self._connect() as db:
                db.execute("PRAGMA journal_mode=WAL")
                db.executescript(SCHEMA)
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

    def create(
        self,
        kind: str,
        request: dict[str, Any],
        base: dict[str, Any],
        scenario: dict[str, Any],
        hold: list[str],
        with_series: bool,
        cases: list[dict[str, Any]],
    ) -> str:
        job_id = uuid.uuid4().hex[:16]
        with self.transaction() as db:
            db.execute(
                "INSERT INTO jobs (id, kind, request, base, scenario, hold, with_series, cases, state, "
                "total, created) VALUES (?, ?, ?, ?, ?, ?, ?, ?, 'queued', ?, ?)",
                (
                    job_id,
                    kind,
                    json.dumps(jsonable(request)),
                    json.dumps(jsonable(base)),
                    json.dumps(jsonable(scenario)),
                    json.dumps(hold),
                    int(with_series),
                    json.dumps(jsonable(cases)),
                    len(cases),
                    time.time(),
                ),
            )
        return job_id

    def get(self, job_id: str) -> dict[str, Any] | None:
        with self._connect() as db:
            row = db.execute(
                "SELECT id, kind, state, total, done, failed, error, created, started, finished "
                "FROM jobs WHERE id = ?",
                (job_id,),
            ).fetchone()
        return dict(row) if row else None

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

    def next_active(self) -> str | None:
        with self._connect() as db:
            row = db.execute(
                "SELECT id FROM jobs WHERE state IN ('queued', 'running') ORDER BY created LIMIT 1"
            ).fetchone()
        return row[0] if row else None

    def set_state(
        self, job_id: str, state: str, *, error: str | None = None, only_if_active: bool = True
    ) -> bool:
        now = time.time()
        with self.transaction() as db:
            cond = " AND state IN ('queued', 'running')" if only_if_active else ""
            cur = db.execute(
                "UPDATE jobs SET state = ?, error = COALESCE(?, error), "
                "started = CASE WHEN ? = 'running' THEN COALESCE(started, ?) ELSE started END, "
                "finished = CASE WHEN ? IN ('done', 'failed', 'cancelled') THEN ? ELSE finished END "
                "WHERE id = ?" + cond,
                (state, error, state, now, state, now, job_id),
            )
            return cur.rowcount == 1

    def record(self, job_id: str, idx: int, row: dict[str, Any]) -> bool:
        """Write a case's row once; returns False if it was already there."""
        return self.record_many(job_id, [(idx, row)]) == 1

    def record_many(self, job_id: str, rows: list[tuple[int, dict[str, Any]]]) -> int:
        """Write the rows of several cases in one transaction, each once; returns how many were new.

        Nothing is written to a job that is no longer active: once a cancel has answered, a batch
        still in flight lands nowhere (the state is read in the same transaction as the writes).
        """
        new = failed = 0
        with self.transaction() as db:
            state = db.execute("SELECT state FROM jobs WHERE id = ?", (job_id,)).fetchone()
            if state is None or state[0] not in ACTIVE:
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


# The function that runs a batch of a job's cases, by job kind: run_cases(base, cases, scenario,
# hold, with_series) -> rows, unless the kind names another with the same signature. A stability
# map's cases are a grid, each row classified (model.stability.map_cases).
CASE_RUNNERS: dict[str, Callable[..., list[dict[str, Any]]]] = {"stability_map": map_cases}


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


class JobRunner:
    """Runs the active jobs of a :class:`JobStore` one after the other, in a thread."""

    def __init__(self, settings: Settings, store: JobStore | None = None) -> None:
        self.settings = settings
        self.unavailable: str | None = None  # why there is no job store (the jobs routes say it)
        self.degraded: str | None = None  # the last storage error while the store cannot write
        try:
            self.store = store or JobStore(settings.job_db_path)
        except StoreUnavailable as exc:
            log.error("jobs are unavailable: %s", exc)
            self.unavailable = str(exc)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._cancelled: set[str] = set()
        self._thread: threading.Thread | None = None
        self._pool: _LocalPool | _DaskPool | None = None
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {}
        self._counts_at = -math.inf

    # --- lifecycle ---
    def start(self) -> None:
        if self.unavailable is not None:
            return
        self._thread = threading.Thread(target=self._loop, name="apu-servo-jobs", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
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
                self._step()
                self.degraded, backoff = None, 0.5
            except (sqlite3.Error, OSError) as exc:
                self.degraded = f"the job store cannot write: {type(exc).__name__}: {exc}"
                log.error("jobs: %s (retrying in %.1f s)", self.degraded, backoff)
                self._stop.wait(backoff)
                backoff = min(2 * backoff, 10.0)

    def _step(self) -> None:
        job_id = self.store.next_active()
        if job_id is None:
            self._wake.wait(1.0)
            self._wake.clear()
            return
        try:
            self._run(job_id)
        except (sqlite3.Error, OSError):
            raise  # the store's fault, not the job's: the loop retries it
        except Exception as exc:  # the executor itself failed: mark the job, keep serving
            log.exception("job %s failed", job_id)
            if not self._stop.is_set():
                self.store.set_state(job_id, "failed", error=f"{type(exc).__name__}: {exc}")

    def _run(self, job_id: str) -> None:
        job = self.store.load(job_id)
        if job is None:
            return
        self.store.set_state(job_id, "running")
        pending = [i for i in range(job["total"]) if i not in job["done_idx"]]
        base, scen, hold, ws = (
            job["base"],
            job["scenario"],
            tuple(job["hold"]),
            bool(job["with_series"]),
        )
        pool = self._executor()
        run = CASE_RUNNERS.get(job["kind"], run_cases)
        window = max(2, 2 * pool.slots)
        size = self.settings.job_batch_cases or batch_size(len(pending), pool.slots)
        inflight: dict[Any, list[int]] = {}
        queue = batches(pending, size)[::-1]
        breaks = 0  # pool breaks since the last batch that finished
        while queue or inflight:
            if self._stop.is_set():
                for f in inflight:
                    f.cancel()
                return  # the job stays 'running' in the database and resumes on the next start
            if job_id in self._cancelled or self.store.get(job_id)["state"] == "cancelled":  # type: ignore[index]
                for f in inflight:
                    f.cancel()
                return
            while queue and len(inflight) < window:
                idx = queue.pop()
                inflight[pool.submit(run, base, [job["cases"][i] for i in idx], scen, hold, ws)] = idx
            done, _ = _wait_any(set(inflight), timeout=0.5)
            for f in done:
                idx = inflight.pop(f)
                try:
                    rows = f.result()
                except BrokenProcessPool:
                    # a worker died: rebuild the pool and run every unfinished batch again, but
                    # not forever (workers that cannot even start would break it every time)
                    breaks += 1
                    if breaks > 3:
                        pool.broken()
                        raise RuntimeError("the job's worker processes keep dying") from None
                    pool.broken()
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
        self.store.set_state(job_id, "done")
