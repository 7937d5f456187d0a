"""The SQLite results history: schema and migrations, jobs and metrics, concurrency, export."""

from __future__ import annotations

import csv
import json
import sqlite3
import threading
from pathlib import Path

import pytest

from bench import history
from bench.history import History, HistoryError


def scores(*metrics: tuple[str, float | None, str]) -> dict:
    return {
        "metrics": [
            {"name": name, "value": value, "unit": unit, "params": {"tolerance": 0.05}}
            for name, value, unit in metrics
        ],
        "dataset": "ignored",
    }


def job(key: str, **extra) -> dict:
    base = {"key": key, "scene": "copper", "method": "colmap", "seed": 1, "status": "complete"}
    return {**base, **extra}


def raw(path: Path) -> sqlite3.Connection:
    """A plain connection, to look at the file behind History's back."""
    return sqlite3.connect(path)


def columns(conn: sqlite3.Connection, table: str) -> list[str]:
    return [row[1] for row in conn.execute(f"PRAGMA table_info({table})")]


@pytest.fixture
def db(tmp_path: Path):
    with History(tmp_path / "results.sqlite") as h:
        yield h


# -- schema and migrations ---------------------------------------------------------------------


def test_new_database_has_schema_and_version(tmp_path: Path):
    path = tmp_path / "results.sqlite"
    with History(path) as h:
        assert h.conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert h.conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1
        assert h.conn.execute("PRAGMA busy_timeout").fetchone()[0] == 30000
    assert path.is_file()
    conn = raw(path)
    tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    assert tables == {"meta", "sweeps", "jobs", "metrics"}
    version = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0]
    assert version == str(history.SCHEMA_VERSION) == "1"
    assert "attempts" in columns(conn, "jobs")
    indexes = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'index'")}
    assert "metrics_name" in indexes
    conn.close()


def test_reopen_keeps_data_and_does_not_migrate_again(tmp_path: Path):
    path = tmp_path / "results.sqlite"
    with History(path) as h:
        sweep = h.start_sweep("s1", {"scenes": ["copper"]})
        h.record_job(sweep, job("a"), scores(("ate_rmse", 0.01, "m")))
    with History(path) as h:
        assert h.find_sweep("s1") == sweep
        assert h.finished_keys(sweep) == {"a"}


def test_empty_file_is_version_zero_and_gets_created(tmp_path: Path):
    path = tmp_path / "results.sqlite"
    path.touch()  # a zero-byte file is an empty SQLite database: version 0
    with History(path) as h:
        assert h.last_sweep() is None
        sweep = h.start_sweep("s", {})
        assert h.find_sweep("s") == sweep


def test_missing_folder_refused(tmp_path: Path):
    with pytest.raises(HistoryError, match="does not exist"):
        History(tmp_path / "nowhere" / "results.sqlite")


def test_migration_to_a_newer_version_applies_and_keeps_data(tmp_path: Path, monkeypatch):
    path = tmp_path / "results.sqlite"
    with History(path) as h:
        sweep = h.start_sweep("s1", {"seeds": [1]})
        h.record_job(sweep, job("a"), scores(("ate_rmse", 0.25, "m")))

    migrations = {
        **history.MIGRATIONS,
        2: ["ALTER TABLE jobs ADD COLUMN gpu TEXT", "UPDATE jobs SET gpu = 'none'"],
    }
    monkeypatch.setattr(history, "MIGRATIONS", migrations)
    monkeypatch.setattr(history, "SCHEMA_VERSION", 2)
    with History(path) as h:
        (row,) = h.jobs(sweep)
        assert row["gpu"] == "none"
        assert row["key"] == "a"
        assert [m["value"] for m in h.metrics(sweep)] == [0.25]
        # Recording still works on the migrated schema.
        h.record_job(sweep, job("b"), None)
        assert [(r["key"], r["gpu"]) for r in h.jobs(sweep)] == [("a", "none"), ("b", None)]
    conn = raw(path)
    assert conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == "2"
    assert "gpu" in columns(conn, "jobs")
    conn.close()


def test_migration_from_version_zero_applies_every_step(tmp_path: Path, monkeypatch):
    path = tmp_path / "results.sqlite"
    path.touch()
    migrations = {**history.MIGRATIONS, 2: ["ALTER TABLE sweeps ADD COLUMN note TEXT"]}
    monkeypatch.setattr(history, "MIGRATIONS", migrations)
    monkeypatch.setattr(history, "SCHEMA_VERSION", 2)
    History(path).close()
    conn = raw(path)
    assert "note" in columns(conn, "sweeps")
    assert "status" in columns(conn, "jobs")
    assert conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == "2"
    conn.close()


def test_failed_migration_leaves_the_old_schema(tmp_path: Path, monkeypatch):
    path = tmp_path / "results.sqlite"
    with History(path) as h:
        h.start_sweep("s1", {})
    migrations = {
        **history.MIGRATIONS,
        2: ["ALTER TABLE jobs ADD COLUMN gpu TEXT", "ALTER TABLE no_such_table ADD COLUMN x"],
    }
    monkeypatch.setattr(history, "MIGRATIONS", migrations)
    monkeypatch.setattr(history, "SCHEMA_VERSION", 2)
    with pytest.raises(HistoryError, match="migration to schema version 2 failed"):
        History(path)
    conn = raw(path)
    # One transaction: the first statement of the failed migration is undone too.
    assert "gpu" not in columns(conn, "jobs")
    assert conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == "1"
    assert conn.execute("SELECT name FROM sweeps").fetchall() == [("s1",)]
    conn.close()


def test_newer_schema_refused_naming_the_file(tmp_path: Path):
    path = tmp_path / "results.sqlite"
    History(path).close()
    conn = raw(path)
    with conn:
        conn.execute("UPDATE meta SET value = '7' WHERE key = 'schema_version'")
    conn.close()
    with pytest.raises(HistoryError) as info:
        History(path)
    assert str(info.value) == (
        f"{path}: results schema version 7 is newer than this BoreBench (1); upgrade BoreBench"
    )


def test_non_database_file_refused(tmp_path: Path):
    path = tmp_path / "notes.sqlite"
    content = b"these are my notes, not a database\n" * 100
    path.write_bytes(content)
    with pytest.raises(HistoryError) as info:
        History(path)
    message = str(info.value)
    assert message.startswith(f"{path}: not a BoreBench results database")
    assert "\n" not in message
    assert path.read_bytes() == content  # refused without touching it


def test_foreign_sqlite_database_refused_untouched(tmp_path: Path):
    path = tmp_path / "other.sqlite"
    conn = raw(path)
    with conn:
        conn.execute("CREATE TABLE songs (title TEXT)")
    conn.close()
    with pytest.raises(HistoryError) as info:
        History(path)
    message = str(info.value)
    assert message.startswith(f"{path}: not a BoreBench results database")
    assert "songs" in message
    assert "\n" not in message
    conn = raw(path)
    # Its journal mode was not switched to WAL, and no table was added.
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    assert [r[0] for r in conn.execute("SELECT name FROM sqlite_master")] == ["songs"]
    conn.close()


def test_closed_history_refuses_use(tmp_path: Path):
    h = History(tmp_path / "results.sqlite")
    h.close()
    h.close()  # twice is harmless
    with pytest.raises(HistoryError, match="closed"):
        h.last_sweep()


# -- sweeps and jobs ---------------------------------------------------------------------------


def test_start_sweep_resumes_by_name(db: History):
    first = db.start_sweep("nightly", {"scenes": ["copper"]}, git_commit="abc", host="box")
    again = db.start_sweep("nightly", {"scenes": ["copper"]})
    other = db.start_sweep("weekly", {})
    assert first == again != other
    assert db.find_sweep("nightly") == first
    assert db.find_sweep("missing") is None
    row = db.conn.execute("SELECT * FROM sweeps WHERE id = ?", (first,)).fetchone()
    assert json.loads(row["matrix"]) == {"scenes": ["copper"]}
    assert (row["git_commit"], row["host"]) == ("abc", "box")
    assert row["started"].endswith("+00:00")  # UTC ISO time


def test_record_job_and_read_back(db: History):
    sweep = db.start_sweep("s", {})
    full = job(
        "copper/colmap/1",
        spec_hash="s1",
        conf_hash="c1",
        versions={"colmap": "4.2"},
        git_commit="abc",
        host="box",
        timings={"run": 12.5, "score": 1.0},
        attempts=1,
        started="2025-01-01T00:00:00+00:00",
        finished="2025-01-01T00:01:00+00:00",
    )
    job_id = db.record_job(sweep, full, scores(("ate_rmse", 0.012, "m"), ("coverage", 0.9, "1")))
    (row,) = db.jobs(sweep)
    assert row["id"] == job_id
    assert row["versions"] == {"colmap": "4.2"}
    assert row["timings"] == {"run": 12.5, "score": 1.0}
    assert (row["spec_hash"], row["conf_hash"], row["reason"]) == ("s1", "c1", None)
    assert row["finished"] == "2025-01-01T00:01:00+00:00"
    assert db.metrics(sweep) == [
        {
            "key": "copper/colmap/1",
            "scene": "copper",
            "method": "colmap",
            "seed": 1,
            "status": "complete",
            "name": "ate_rmse",
            "value": 0.012,
            "unit": "m",
            "params": {"tolerance": 0.05},
        },
        {
            "key": "copper/colmap/1",
            "scene": "copper",
            "method": "colmap",
            "seed": 1,
            "status": "complete",
            "name": "coverage",
            "value": 0.9,
            "unit": "1",
            "params": {"tolerance": 0.05},
        },
    ]
    assert db.finished_keys(sweep) == {"copper/colmap/1"}


def test_record_same_key_replaces_job_and_metrics(db: History):
    sweep = db.start_sweep("s", {})
    db.record_job(sweep, job("a", status="failed", reason="crashed"), None)
    db.record_job(sweep, job("b"), scores(("ate_rmse", 1.0, "m")))
    db.record_job(sweep, job("a", attempts=2), scores(("ate_rmse", 0.5, "m"), ("rpe", 0.1, "1")))
    db.record_job(sweep, job("a", attempts=3), scores(("ate_rmse", 0.4, "m")))
    rows = {r["key"]: r for r in db.jobs(sweep)}
    assert set(rows) == {"a", "b"}
    assert (rows["a"]["status"], rows["a"]["attempts"], rows["a"]["reason"]) == (
        "complete",
        3,
        None,
    )
    assert [(m["key"], m["name"], m["value"]) for m in db.metrics(sweep)] == [
        ("b", "ate_rmse", 1.0),
        ("a", "ate_rmse", 0.4),
    ]
    # The cascade removed the replaced job's metric rows rather than orphaning them.
    assert db.conn.execute("SELECT count(*) FROM metrics").fetchone()[0] == 2
    assert db.finished_keys(sweep) == {"a", "b"}


def test_failed_job_with_reason(db: History):
    sweep = db.start_sweep("s", {})
    db.record_job(
        sweep,
        {"key": "k", "scene": "tiny", "method": "m", "status": "failed", "reason": "OOM"},
        None,
    )
    (row,) = db.jobs(sweep)
    assert (row["status"], row["reason"]) == ("failed", "OOM")
    # Missing optional keys are NULL; attempts falls back to its default of 1.
    assert (row["seed"], row["versions"], row["timings"], row["attempts"]) == (None, None, None, 1)
    assert db.finished_keys(sweep) == set()
    assert db.metrics(sweep) == []


@pytest.mark.parametrize("status", ["running", None, "Complete"])
def test_bad_status_refused(db: History, status):
    sweep = db.start_sweep("s", {})
    with pytest.raises(HistoryError):
        db.record_job(sweep, job("a", status=status), None)
    assert db.jobs(sweep) == []


def test_unknown_sweep_refused(db: History):
    with pytest.raises(HistoryError, match="FOREIGN KEY"):
        db.record_job(12345, job("a"), None)
    assert db.conn.execute("SELECT count(*) FROM jobs").fetchone()[0] == 0


@pytest.mark.parametrize(
    "bad",
    [
        {"name": None, "value": 1.0, "unit": "m"},  # NOT NULL fails inside SQLite
        {"name": "x", "value": "fast", "unit": "m"},  # text SQLite would silently keep
        "not a metric",
    ],
)
def test_bad_metric_row_leaves_no_partial_write(db: History, bad):
    sweep = db.start_sweep("s", {})
    db.record_job(sweep, job("keep"), scores(("ate_rmse", 0.3, "m")))
    bad_scores = scores(("ate_rmse", 0.1, "m"))
    bad_scores["metrics"].append(bad)
    with pytest.raises(HistoryError, match="'new'"):
        db.record_job(sweep, job("new"), bad_scores)
    # Retrying an existing job with bad scores must not lose the earlier record either.
    with pytest.raises(HistoryError, match="'keep'"):
        db.record_job(sweep, job("keep", attempts=2), bad_scores)
    assert [(r["key"], r["attempts"]) for r in db.jobs(sweep)] == [("keep", 1)]
    assert [(m["key"], m["value"]) for m in db.metrics(sweep)] == [("keep", 0.3)]
    assert db.conn.execute("SELECT count(*) FROM metrics").fetchone()[0] == 1
    assert not db.conn.in_transaction


def test_concurrent_writers_all_land(tmp_path: Path):
    path = tmp_path / "results.sqlite"
    with History(path) as h:
        sweep = h.start_sweep("s", {})
    per_thread = 20
    barrier = threading.Barrier(3)
    errors: list[BaseException] = []
    seen_by_reader: list[int] = []
    writing = threading.Event()

    def writer(name: str) -> None:
        try:
            with History(path) as mine:
                assert mine.start_sweep("s", {}) == sweep
                barrier.wait(timeout=30)
                for i in range(per_thread):
                    mine.record_job(
                        sweep,
                        job(f"{name}/{i}", seed=i),
                        scores(("ate_rmse", float(i), "m"), ("coverage", 1.0, "1")),
                    )
        except BaseException as exc:  # reported by the main thread
            errors.append(exc)

    def reader() -> None:
        try:
            with History(path) as mine:
                barrier.wait(timeout=30)
                while writing.is_set():
                    seen_by_reader.append(len(mine.finished_keys(sweep)))
        except BaseException as exc:
            errors.append(exc)

    writing.set()
    threads = [threading.Thread(target=writer, args=(n,)) for n in ("t1", "t2")]
    reading = threading.Thread(target=reader)
    for t in [*threads, reading]:
        t.start()
    for t in threads:
        t.join(timeout=120)
    writing.clear()
    reading.join(timeout=30)
    assert errors == []
    with History(path) as h:
        keys = h.finished_keys(sweep)
        assert keys == {f"{n}/{i}" for n in ("t1", "t2") for i in range(per_thread)}
        assert len(h.metrics(sweep)) == 2 * 2 * per_thread
    # The reader was never blocked into an error, and never saw more jobs than were written.
    assert seen_by_reader
    assert max(seen_by_reader) <= 2 * per_thread


# -- queries across sweeps ---------------------------------------------------------------------


def test_metric_over_time_and_last_sweep_order_by_start(db: History, monkeypatch):
    # The sweep created second started earlier: ordering must follow `started`, not the id.
    monkeypatch.setattr(history, "_utc_now", lambda: "2025-02-01T00:00:00.000000+00:00")
    new = db.start_sweep("february", {}, git_commit="feb")
    monkeypatch.setattr(history, "_utc_now", lambda: "2025-01-01T00:00:00.000000+00:00")
    old = db.start_sweep("january", {}, git_commit="jan")
    assert db.last_sweep() == new

    db.record_job(new, job("c/a", seed=2), scores(("ate_rmse", 0.2, "m")))
    db.record_job(new, job("c/b", method="orbslam", git_commit="own"), scores(("ate_rmse", 9, "m")))
    db.record_job(old, job("c/a", seed=2), scores(("ate_rmse", 0.3, "m"), ("rpe", 5.0, "1")))
    db.record_job(
        old, job("t/a", scene="tiny", status="failed"), scores(("ate_rmse", 99.0, "m"))
    )  # failed jobs are left out

    rows = db.metric_over_time("ate_rmse", scene="copper", method="colmap")
    assert rows == [
        {
            "sweep": "january",
            "started": "2025-01-01T00:00:00.000000+00:00",
            "scene": "copper",
            "method": "colmap",
            "seed": 2,
            "git_commit": "jan",  # the job has none: its sweep's
            "value": 0.3,
        },
        {
            "sweep": "february",
            "started": "2025-02-01T00:00:00.000000+00:00",
            "scene": "copper",
            "method": "colmap",
            "seed": 2,
            "git_commit": "feb",
            "value": 0.2,
        },
    ]
    every = db.metric_over_time("ate_rmse")
    assert [(r["sweep"], r["method"], r["git_commit"], r["value"]) for r in every] == [
        ("january", "colmap", "jan", 0.3),
        ("february", "colmap", "feb", 0.2),
        ("february", "orbslam", "own", 9.0),
    ]
    assert db.metric_over_time("ate_rmse", scene="tiny") == []
    assert [r["value"] for r in db.metric_over_time("rpe")] == [5.0]


# -- export ------------------------------------------------------------------------------------


def filled(db: History) -> int:
    sweep = db.start_sweep("nightly", {"scenes": ["copper"]})
    db.record_job(sweep, job("c/1"), scores(("ate_rmse", 0.1 + 0.2, "m"), ("coverage", None, "1")))
    db.record_job(sweep, job("c/2", seed=2, status="failed", reason="diverged"), None)
    db.record_job(sweep, job("c/3", seed=3), scores(("ate_rmse", 0.5, "m")))
    return sweep


def test_export_csv(db: History, tmp_path: Path):
    sweep = filled(db)
    out = db.export(sweep, tmp_path / "nightly.csv", "csv")
    assert out == tmp_path / "nightly.csv"
    with out.open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["sweep", "key", "scene", "method", "seed", "status", "name", "value", "unit"]
    assert rows[1:] == [
        ["nightly", "c/1", "copper", "colmap", "1", "complete", "ate_rmse", repr(0.1 + 0.2), "m"],
        ["nightly", "c/1", "copper", "colmap", "1", "complete", "coverage", "", "1"],
        ["nightly", "c/3", "copper", "colmap", "3", "complete", "ate_rmse", "0.5", "m"],
    ]
    assert float(rows[1][7]) == 0.1 + 0.2  # full precision survives
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


def test_export_json(db: History, tmp_path: Path):
    sweep = filled(db)
    out = db.export(sweep, tmp_path / "nightly.json", "json")
    data = json.loads(out.read_text())
    assert data["sweep"] == "nightly"
    assert [(j["key"], j["status"], j["reason"]) for j in data["jobs"]] == [
        ("c/1", "complete", None),
        ("c/2", "failed", "diverged"),
        ("c/3", "complete", None),
    ]
    assert data["metrics"] == db.metrics(sweep)
    assert data["metrics"][0]["params"] == {"tolerance": 0.05}


def test_export_replaces_an_existing_file(db: History, tmp_path: Path):
    sweep = filled(db)
    out = tmp_path / "nightly.csv"
    out.write_text("old content\n")
    out.chmod(0o640)
    db.export(sweep, out, "csv")
    assert out.read_text().startswith("sweep,key,")
    assert out.stat().st_mode & 0o777 == 0o640
    # No temporary file left behind (the WAL's own files aside).
    names = {p.name for p in tmp_path.iterdir()} - {"results.sqlite-wal", "results.sqlite-shm"}
    assert names == {"nightly.csv", "results.sqlite"}


def test_export_unknown_format_or_sweep_refused(db: History, tmp_path: Path):
    sweep = filled(db)
    with pytest.raises(HistoryError, match="unknown export format 'xlsx'"):
        db.export(sweep, tmp_path / "x.xlsx", "xlsx")
    with pytest.raises(HistoryError, match="no sweep with id 999"):
        db.export(999, tmp_path / "x.csv", "csv")
    assert not (tmp_path / "x.xlsx").exists()
    assert not (tmp_path / "x.csv").exists()


def test_readers_refuse_an_empty_file_and_leave_it_empty(tmp_path: Path):
    """history / gate / report open with create=False: a 0-byte file gets no schema."""
    empty = tmp_path / "results.sqlite"
    empty.write_bytes(b"")
    with pytest.raises(HistoryError, match="not a results history"):
        History(empty, create=False)
    assert empty.stat().st_size == 0


def test_history_cli_one_line_errors(tmp_path: Path):
    """`borebench history`: a 0-byte file, an unknown --metric, --export into a missing
    folder are one-line errors (exit 1) that change nothing."""
    import subprocess
    import sys

    exe = str(Path(sys.executable).with_name("borebench"))
    empty = tmp_path / "empty.sqlite"
    empty.write_bytes(b"")
    path = tmp_path / "results.sqlite"
    with History(path) as h:
        h.record_job(
            h.start_sweep("s", {}), job("copper/colmap/1"), scores(("ate_rmse", 0.01, "m"))
        )
    cases = [
        ([str(empty)], "not a results history"),
        ([str(path), "--metric", "banana"], "--metric banana"),
        ([str(path), "--export", str(tmp_path / "no" / "x.csv")], "does not exist"),
    ]
    for args, message in cases:
        result = subprocess.run([exe, "history", *args], capture_output=True, text=True)
        assert result.returncode == 1, (args, result.stdout)
        assert len(result.stderr.strip().splitlines()) == 1 and message in result.stderr, args
    assert empty.stat().st_size == 0 and not (tmp_path / "no").exists()
