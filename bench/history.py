"""The results history of benchmark sweeps: one SQLite file, standard library sqlite3 only.

A sweep is a named run of a job matrix; each job (scene x method x seed) is recorded with its
status and the metric rows of its scores.json. Re-running a sweep of the same name resumes it:
`finished_keys` tells which jobs are already complete, and recording a job again replaces it.

The schema is versioned (`meta.schema_version`); `MIGRATIONS[v]` brings a database from
version v-1 to v, and opening an older file applies the missing ones in one transaction.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import math
import sqlite3
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from types import TracebackType
from typing import Any

from formats.errors import BoreBenchError
from formats.files import write_text

from . import catalogue

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1

# Version -> statements that bring the schema from version-1 to version. Version 0 is a new,
# empty file, so migration 1 creates everything, the meta table included.
MIGRATIONS: dict[int, list[str]] = {
    1: [
        "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)",
        """CREATE TABLE sweeps (
            id INTEGER PRIMARY KEY,
            name TEXT NOT NULL UNIQUE,
            matrix TEXT NOT NULL,  -- JSON
            started TEXT NOT NULL,
            git_commit TEXT,
            host TEXT
        )""",
        """CREATE TABLE jobs (
            id INTEGER PRIMARY KEY,
            sweep_id INTEGER NOT NULL REFERENCES sweeps(id),
            key TEXT NOT NULL,
            scene TEXT NOT NULL,
            method TEXT NOT NULL,
            seed INTEGER,
            spec_hash TEXT,
            conf_hash TEXT,
            versions TEXT,  -- JSON
            git_commit TEXT,
            host TEXT,
            status TEXT NOT NULL CHECK(status IN ('complete', 'failed')),
            reason TEXT,
            timings TEXT,  -- JSON
            attempts INTEGER NOT NULL DEFAULT 1,
            started TEXT,
            finished TEXT,
            dataset_dir TEXT,  -- where the job's dataset and run folder are
            run_dir TEXT,
            UNIQUE(sweep_id, key)
        )""",
        """CREATE TABLE metrics (
            job_id INTEGER NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
            name TEXT NOT NULL,
            value REAL,
            unit TEXT,
            params TEXT  -- JSON
        )""",
        "CREATE INDEX metrics_name ON metrics(name)",
        # Not in the brief's list, but every read of a sweep's metrics joins on job_id, and
        # the cascade on job replacement scans it: without an index both are full scans.
        "CREATE INDEX metrics_job ON metrics(job_id)",
    ],
}

STATUSES = ("complete", "failed")
EXPORT_FORMATS = ("csv", "json")
CSV_HEADER = ("sweep", "key", "scene", "method", "seed", "status", "name", "value", "unit")

# Columns of `jobs` that hold JSON, decoded on the way out.
_JOB_JSON = ("versions", "timings")
_JOB_OPTIONAL = (
    "seed",
    "spec_hash",
    "conf_hash",
    "git_commit",
    "host",
    "reason",
    "started",
    "finished",
    "dataset_dir",
    "run_dir",
)
BUSY_TIMEOUT_MS = 30000


class HistoryError(BoreBenchError):
    """A results database that cannot be opened, read or written as asked."""


def _utc_now() -> str:
    # Fixed width (microseconds always present) so that the text sorts like the time.
    return datetime.now(UTC).isoformat(timespec="microseconds")


def _dumps(value: Any) -> str | None:
    # sort_keys: the same content gives the same text, so stored JSON can be compared.
    return None if value is None else json.dumps(value, sort_keys=True)


def _loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _metric_value(value: Any) -> float | None:
    """A metric value as stored: a real number or NULL. Refuses text, which SQLite would keep."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"metric value {value!r} is not a number")
    value = float(value)
    # SQLite stores NaN as NULL anyway; say so explicitly rather than rely on it.
    return None if math.isnan(value) else value


class History:
    """The results history in one SQLite file; one object per thread (connections are not shared).

    Writes are serialised by SQLite (BEGIN IMMEDIATE, waiting up to `BUSY_TIMEOUT_MS`); readers
    run concurrently with a writer thanks to WAL.
    """

    def __init__(self, path: Path, create: bool = True) -> None:
        """`create=False` (readers: history, gate, report): a file without our schema
        (empty, 0 bytes) is refused instead of having one written into it."""
        self.path = Path(path)
        self.create = create
        if not self.path.parent.is_dir():
            raise HistoryError(f"{self.path}: folder {self.path.parent} does not exist")
        try:
            # isolation_level=None: no implicit transactions; every write below opens its own
            # explicit one, so DDL in migrations is transactional too.
            self._conn: sqlite3.Connection | None = sqlite3.connect(
                self.path, isolation_level=None, timeout=BUSY_TIMEOUT_MS / 1000
            )
        except sqlite3.Error as exc:
            raise HistoryError(f"{self.path}: cannot open results database: {exc}") from exc
        try:
            self._open()
        except BaseException:
            self.close()
            raise

    # -- opening and migrating ---------------------------------------------------------------

    def _open(self) -> None:
        conn = self.conn
        conn.row_factory = sqlite3.Row
        conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
        conn.execute("PRAGMA foreign_keys = ON")
        # Identify the file before changing anything in it: a foreign SQLite file must not
        # have its journal mode switched by a refused open.
        version = self._schema_version()
        if version == 0 and not self.create:
            raise HistoryError(f"{self.path}: not a results history (empty: no BoreBench tables)")
        self._refuse_newer(version)
        mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        if str(mode).lower() != "wal":
            # E.g. a file system without shared memory; still correct, only less concurrent.
            log.warning("%s: journal mode is %s, not WAL", self.path, mode)
        if version < SCHEMA_VERSION:
            self._migrate()
        log.debug("opened results database %s (schema %d)", self.path, SCHEMA_VERSION)

    def _not_ours(self, reason: str) -> HistoryError:
        reason = " ".join(reason.split())  # one line whatever SQLite said
        return HistoryError(f"{self.path}: not a BoreBench results database ({reason})")

    def _schema_version(self) -> int:
        """The file's schema version; 0 for a new, empty file. Refuses files that are not ours."""
        try:
            tables = {
                row[0]
                for row in self.conn.execute(
                    "SELECT name FROM sqlite_master WHERE type = 'table' "
                    "AND name NOT LIKE 'sqlite_%'"
                )
            }
            if "meta" not in tables:
                if tables:
                    raise self._not_ours(f"tables {', '.join(sorted(tables))} but no meta table")
                return 0
            row = self.conn.execute(
                "SELECT value FROM meta WHERE key = 'schema_version'"
            ).fetchone()
        except sqlite3.DatabaseError as exc:
            raise self._not_ours(str(exc)) from exc
        if row is None:
            raise self._not_ours("meta table without schema_version")
        try:
            return int(row[0])
        except (TypeError, ValueError):
            raise self._not_ours(f"schema_version {row[0]!r} is not an integer") from None

    def _refuse_newer(self, version: int) -> None:
        if version > SCHEMA_VERSION:
            raise HistoryError(
                f"{self.path}: results schema version {version} is newer than this BoreBench "
                f"({SCHEMA_VERSION}); upgrade BoreBench"
            )

    def _migrate(self) -> None:
        """Apply the missing migrations, all in one transaction: a failure leaves the old file."""
        with self._write():
            # Read again under the write lock: another process may have migrated meanwhile.
            version = self._schema_version()
            self._refuse_newer(version)
            if version == SCHEMA_VERSION:
                return
            for target in range(version + 1, SCHEMA_VERSION + 1):
                if target not in MIGRATIONS:
                    raise HistoryError(f"{self.path}: no migration to schema version {target}")
                try:
                    for statement in MIGRATIONS[target]:
                        self.conn.execute(statement)
                except sqlite3.Error as exc:
                    raise HistoryError(
                        f"{self.path}: migration to schema version {target} failed: {exc}"
                    ) from exc
            self.conn.execute(
                "INSERT OR REPLACE INTO meta (key, value) VALUES ('schema_version', ?)",
                (str(SCHEMA_VERSION),),
            )
        log.info("%s: results schema migrated from %d to %d", self.path, version, SCHEMA_VERSION)

    # -- connection and transactions ---------------------------------------------------------

    @property
    def conn(self) -> sqlite3.Connection:
        """The open connection; HistoryError once closed."""
        if self._conn is None:
            raise HistoryError(f"{self.path}: results database is closed")
        return self._conn

    @contextlib.contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        # IMMEDIATE takes the write lock up front, so two writers queue on busy_timeout instead
        # of one failing with SQLITE_BUSY when it upgrades a read lock mid-transaction.
        conn = self.conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            yield conn
            conn.execute("COMMIT")
        except BaseException:
            # Some errors (e.g. a full disk) end the transaction themselves; ROLLBACK then fails.
            if conn.in_transaction:
                conn.execute("ROLLBACK")
            raise

    @contextlib.contextmanager
    def _read(self) -> Iterator[sqlite3.Connection]:
        # One read transaction for reads spanning several statements: a consistent snapshot
        # even while another connection writes.
        conn = self.conn
        conn.execute("BEGIN")
        try:
            yield conn
        finally:
            conn.execute("COMMIT")

    def close(self) -> None:
        """Close the connection; closing twice is harmless."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> History:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- writing -----------------------------------------------------------------------------

    def start_sweep(
        self,
        name: str,
        matrix: dict,
        git_commit: str | None = None,
        host: str | None = None,
    ) -> int:
        """The id of sweep `name`: the existing one (a re-run resumes it) or a new one."""
        with self._write() as conn:
            row = conn.execute("SELECT id, matrix FROM sweeps WHERE name = ?", (name,)).fetchone()
            if row is not None:
                if _loads(row["matrix"]) != matrix:
                    # Resuming under a changed matrix mixes jobs of two designs; allowed (a
                    # matrix may grow) but worth a word.
                    log.warning("sweep %r resumed with a different matrix", name)
                log.info("resuming sweep %r (id %d)", name, row["id"])
                return int(row["id"])
            cursor = conn.execute(
                "INSERT INTO sweeps (name, matrix, started, git_commit, host) "
                "VALUES (?, ?, ?, ?, ?)",
                (name, _dumps(matrix), _utc_now(), git_commit, host),
            )
        log.info("started sweep %r (id %d)", name, cursor.lastrowid)
        return int(cursor.lastrowid)

    def record_job(self, sweep_id: int, job: dict, scores: dict | None) -> int:
        """Record a job and the metrics of its scores.json in one transaction; returns its id.

        Recording the same (sweep_id, key) again replaces the earlier job and its metrics.
        """
        for required in ("key", "scene", "method", "status"):
            if job.get(required) is None:
                raise HistoryError(f"{self.path}: job has no {required!r}: {job!r}")
        key = job["key"]
        if job["status"] not in STATUSES:
            raise HistoryError(
                f"{self.path}: job {key!r}: status {job['status']!r} is not one of "
                f"{', '.join(STATUSES)}"
            )
        metrics = (scores or {}).get("metrics") or []
        row = {name: job.get(name) for name in _JOB_OPTIONAL}
        row.update(
            sweep_id=sweep_id,
            key=key,
            scene=job["scene"],
            method=job["method"],
            status=job["status"],
            versions=_dumps(job.get("versions")),
            timings=_dumps(job.get("timings")),
            attempts=1 if job.get("attempts") is None else job["attempts"],
        )
        columns = ", ".join(row)
        placeholders = ", ".join(f":{name}" for name in row)
        try:
            with self._write() as conn:
                # DELETE then INSERT rather than an upsert: the cascade drops the old metrics.
                conn.execute("DELETE FROM jobs WHERE sweep_id = ? AND key = ?", (sweep_id, key))
                job_id = int(
                    conn.execute(
                        f"INSERT INTO jobs ({columns}) VALUES ({placeholders})", row
                    ).lastrowid
                )
                for index, metric in enumerate(metrics):
                    try:
                        values = (
                            job_id,
                            metric.get("name"),
                            _metric_value(metric.get("value")),
                            metric.get("unit"),
                            _dumps(metric.get("params")),
                        )
                    except (AttributeError, TypeError, ValueError) as exc:
                        raise HistoryError(
                            f"{self.path}: job {key!r}: metric {index}: {exc}"
                        ) from exc
                    conn.execute(
                        "INSERT INTO metrics (job_id, name, value, unit, params) "
                        "VALUES (?, ?, ?, ?, ?)",
                        values,
                    )
        except sqlite3.Error as exc:
            raise HistoryError(f"{self.path}: cannot record job {key!r}: {exc}") from exc
        log.debug("recorded job %r (%s, %d metrics)", key, job["status"], len(metrics))
        return job_id

    # -- reading -----------------------------------------------------------------------------

    def finished_keys(self, sweep_id: int) -> set[str]:
        """Keys of the sweep's complete jobs (the ones a resumed sweep skips)."""
        rows = self.conn.execute(
            "SELECT key FROM jobs WHERE sweep_id = ? AND status = 'complete'", (sweep_id,)
        )
        return {row[0] for row in rows}

    def find_sweep(self, name: str) -> int | None:
        """The id of the sweep called `name`, or None."""
        row = self.conn.execute("SELECT id FROM sweeps WHERE name = ?", (name,)).fetchone()
        return None if row is None else int(row[0])

    def last_sweep(self) -> int | None:
        """The id of the most recent sweep (by start time, then id), or None."""
        row = self.conn.execute(
            "SELECT id FROM sweeps ORDER BY started DESC, id DESC LIMIT 1"
        ).fetchone()
        return None if row is None else int(row[0])

    def sweep_name(self, sweep_id: int) -> str:
        """The name of sweep `sweep_id`; HistoryError if there is none."""
        row = self.conn.execute("SELECT name FROM sweeps WHERE id = ?", (sweep_id,)).fetchone()
        if row is None:
            raise HistoryError(f"{self.path}: no sweep with id {sweep_id}")
        return str(row[0])

    def sweep_header(self, sweep_id: int) -> dict[str, Any]:
        """name, started, git_commit and host of a sweep."""
        with self._read() as conn:
            row = conn.execute(
                "SELECT name, started, git_commit, host FROM sweeps WHERE id = ?", (sweep_id,)
            ).fetchone()
        if row is None:
            raise HistoryError(f"{self.path}: no sweep with id {sweep_id}")
        return dict(row)

    def sweep_matrix(self, sweep_id: int) -> dict[str, Any]:
        """The matrix a sweep was started with (decoded)."""
        with self._read() as conn:
            row = conn.execute("SELECT matrix FROM sweeps WHERE id = ?", (sweep_id,)).fetchone()
        if row is None:
            raise HistoryError(f"{self.path}: no sweep with id {sweep_id}")
        return _loads(row["matrix"])

    def jobs(self, sweep_id: int) -> list[dict]:
        """The sweep's jobs in recording order, JSON columns decoded."""
        rows = self.conn.execute("SELECT * FROM jobs WHERE sweep_id = ? ORDER BY id", (sweep_id,))
        out = []
        for row in rows:
            item = dict(row)
            for name in _JOB_JSON:
                item[name] = _loads(item[name])
            out.append(item)
        return out

    def metrics(self, sweep_id: int) -> list[dict]:
        """The sweep's metric rows with their job's key, scene, method, seed and status."""
        rows = self.conn.execute(
            "SELECT j.key, j.scene, j.method, j.seed, j.status, m.name, m.value, m.unit, m.params "
            "FROM metrics m JOIN jobs j ON j.id = m.job_id WHERE j.sweep_id = ? "
            "ORDER BY j.id, m.rowid",
            (sweep_id,),
        )
        return [{**dict(row), "params": _loads(row["params"])} for row in rows]

    def metric_over_time(
        self, name: str, scene: str | None = None, method: str | None = None
    ) -> list[dict]:
        """One metric across all sweeps, complete jobs only, ordered by sweep start time.

        `git_commit` is the job's, else its sweep's. A catalogue metric is also found
        under its aliases (the names older sweeps wrote), once per job.
        """
        names = [name]
        if catalogue.is_known(name):
            canonical = catalogue.canonical(name)
            names = [canonical, *catalogue.info(canonical).aliases]
        query = (
            "SELECT s.name AS sweep, s.started, j.scene, j.method, j.seed, "
            "COALESCE(j.git_commit, s.git_commit) AS git_commit, m.value, j.id AS job_id "
            "FROM metrics m JOIN jobs j ON j.id = m.job_id JOIN sweeps s ON s.id = j.sweep_id "
            f"WHERE m.name IN ({', '.join('?' * len(names))}) AND j.status = 'complete'"
        )
        params: list[Any] = list(names)
        if scene is not None:
            query += " AND j.scene = ?"
            params.append(scene)
        if method is not None:
            query += " AND j.method = ?"
            params.append(method)
        query += " ORDER BY s.started, s.id, j.scene, j.method, j.seed, j.id, m.rowid"
        rows, seen = [], set()
        for row in map(dict, self.conn.execute(query, params)):
            job = row.pop("job_id")
            if job not in seen:  # an alias and its metric are one number: once per job
                seen.add(job)
                rows.append(row)
        return rows

    # -- export ------------------------------------------------------------------------------

    def export(self, sweep_id: int, path: Path, fmt: str) -> Path:
        """Write the sweep's metric rows to `path` as CSV or JSON, atomically; returns the path."""
        fmt = fmt.lower()
        if fmt not in EXPORT_FORMATS:
            raise HistoryError(
                f"unknown export format {fmt!r}; use one of {', '.join(EXPORT_FORMATS)}"
            )
        path = Path(path)
        with self._read():  # name, jobs and metrics from one snapshot
            name = self.sweep_name(sweep_id)
            metrics = self.metrics(sweep_id)
            jobs = self.jobs(sweep_id) if fmt == "json" else []
        if fmt == "csv":
            buffer = io.StringIO()
            writer = csv.writer(buffer, lineterminator="\n")
            writer.writerow(CSV_HEADER)
            for m in metrics:
                writer.writerow([name, *(m[column] for column in CSV_HEADER[1:])])
            text = buffer.getvalue()
        else:
            text = json.dumps({"sweep": name, "jobs": jobs, "metrics": metrics}, indent=2) + "\n"
        write_text(path, text)
        log.info("exported sweep %r (%d metric rows) to %s", name, len(metrics), path)
        return path
