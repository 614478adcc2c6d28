"""The registry's schema and its migrations (see :mod:`studytool.study.registry`).

The tables a new registry gets (:data:`V3_TABLES`, schema :data:`SCHEMA_VERSION`), schema 2
exactly as it was written, the column lists each migration step keeps, and the steps
themselves (1 -> 2 -> 3, :func:`migrate`), each inside the caller's transaction and audited.
Together with :mod:`studytool.study.registry` the only module of the package that executes SQL.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from studytool.errors import RegistryError
from studytool.types import FACTOR_NAMES

SCHEMA_VERSION = 3
"""The registry schema this code writes (``PRAGMA user_version``)."""


def utc_now() -> str:
    """Wall-clock UTC timestamp, ISO 8601 with microseconds."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def audit(
    conn: sqlite3.Connection,
    action: str,
    *,
    pid: str | None = None,
    detail: Mapping[str, Any] | None = None,
    reason: str | None = None,
) -> None:
    """Append an audit entry (inside the caller's transaction)."""
    conn.execute(
        "INSERT INTO audit (ts, action, pid, detail, reason) VALUES (?, ?, ?, ?, ?)",
        (utc_now(), action, pid, json.dumps(dict(detail or {}), sort_keys=True), reason),
    )


# Schema 2 exactly as it was written (the 1 -> 2 migration creates it; 2 -> 3 starts from it).
_SCHEMA_V2: tuple[str, ...] = (
    "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
    """CREATE TABLE participants (
    pid TEXT PRIMARY KEY, robotics_experience TEXT NOT NULL, grp TEXT NOT NULL,
    alloc_position INTEGER NOT NULL, synthetic INTEGER NOT NULL DEFAULT 0,
    synthetic_seed INTEGER, enrolled_at TEXT NOT NULL, enrolled_on TEXT NOT NULL)""",
    """CREATE TABLE allocation (
    stratum TEXT NOT NULL, position INTEGER NOT NULL, grp TEXT NOT NULL,
    pid TEXT UNIQUE REFERENCES participants (pid),
    PRIMARY KEY (stratum, position))""",
    """CREATE TABLE schedule (
    pid TEXT NOT NULL REFERENCES participants (pid), session INTEGER NOT NULL,
    planned_date TEXT NOT NULL, PRIMARY KEY (pid, session))""",
    """CREATE TABLE sessions (
    pid TEXT NOT NULL REFERENCES participants (pid), session INTEGER NOT NULL,
    testbed TEXT NOT NULL, status TEXT NOT NULL CHECK (status IN ('running', 'complete')),
    session_date TEXT NOT NULL, started_at TEXT NOT NULL, completed_at TEXT,
    override_reason TEXT, PRIMARY KEY (pid, session))""",
    """CREATE TABLE trials (
    id INTEGER PRIMARY KEY AUTOINCREMENT, pid TEXT NOT NULL REFERENCES participants (pid),
    session INTEGER NOT NULL, trial INTEGER NOT NULL, attempt INTEGER NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('trial', 'free_operation')),
    testbed TEXT NOT NULL, mode TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('running', 'complete', 'interrupted')),
    seed INTEGER NOT NULL,
    speed REAL NOT NULL, depth REAL NOT NULL, turn REAL NOT NULL, safety REAL NOT NULL,
    responsiveness REAL NOT NULL,
    outcome TEXT, success INTEGER, fatal INTEGER, time_s REAL, collisions INTEGER, jerk REAL,
    w0 REAL, w1 REAL, w2 REAL, w3 REAL, w4 REAL, w5 REAL,
    path TEXT NOT NULL, salvaged_path TEXT, sha256 TEXT,
    started_at TEXT NOT NULL, finished_at TEXT,
    UNIQUE (pid, session, trial, attempt, kind))""",
    """CREATE TABLE factor_history (
    pid TEXT NOT NULL REFERENCES participants (pid), session INTEGER NOT NULL,
    trial INTEGER NOT NULL, source TEXT NOT NULL,
    speed REAL NOT NULL, depth REAL NOT NULL, turn REAL NOT NULL, safety REAL NOT NULL,
    responsiveness REAL NOT NULL, created_at TEXT NOT NULL, PRIMARY KEY (pid, session, trial))""",
    """CREATE TABLE surveys (
    pid TEXT NOT NULL REFERENCES participants (pid), session TEXT NOT NULL, item TEXT NOT NULL,
    instrument TEXT NOT NULL, value INTEGER NOT NULL, answered_at TEXT NOT NULL,
    PRIMARY KEY (pid, session, item))""",
    """CREATE TABLE expert_reference (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    r_d_speed REAL NOT NULL, r_d_depth REAL NOT NULL, r_d_turn REAL NOT NULL,
    path TEXT, sha256 TEXT, recorded_at TEXT NOT NULL)""",
    """CREATE TABLE files (
    name TEXT PRIMARY KEY, role TEXT NOT NULL, sha256 TEXT NOT NULL,
    frozen INTEGER NOT NULL, recorded_at TEXT NOT NULL)""",
    """CREATE TABLE IF NOT EXISTS audit (
    id INTEGER PRIMARY KEY AUTOINCREMENT, ts TEXT NOT NULL, action TEXT NOT NULL,
    pid TEXT, detail TEXT NOT NULL, reason TEXT)""",
    """CREATE TRIGGER IF NOT EXISTS audit_no_update BEFORE UPDATE ON audit
    BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END""",
    """CREATE TRIGGER IF NOT EXISTS audit_no_delete BEFORE DELETE ON audit
    BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END""",
)

_VOID_REF = "void_id INTEGER REFERENCES session_voids (id)"

# Schema 3: what a new registry gets. Tables in creation order (parents first); each with its
# indexes. ``participants`` is schema 2's plus ``consent_on`` (written the way ``ALTER TABLE ...
# ADD COLUMN`` leaves it, so a migrated registry has exactly this schema).
V3_TABLES: dict[str, tuple[str, ...]] = {
    "meta": (_SCHEMA_V2[0],),
    "participants": (
        """CREATE TABLE participants (
    pid TEXT PRIMARY KEY, robotics_experience TEXT NOT NULL, grp TEXT NOT NULL,
    alloc_position INTEGER NOT NULL, synthetic INTEGER NOT NULL DEFAULT 0,
    synthetic_seed INTEGER, enrolled_at TEXT NOT NULL, enrolled_on TEXT NOT NULL,
    consent_on TEXT)""",
    ),
    "allocation": (_SCHEMA_V2[2],),
    "schedule": (_SCHEMA_V2[3],),
    "session_voids": (
        """CREATE TABLE session_voids (
    id INTEGER PRIMARY KEY AUTOINCREMENT, pid TEXT NOT NULL REFERENCES participants (pid),
    session INTEGER NOT NULL, reason TEXT NOT NULL, voided_at TEXT NOT NULL)""",
    ),
    "sessions": (
        f"""CREATE TABLE sessions (
    pid TEXT NOT NULL REFERENCES participants (pid), session INTEGER NOT NULL,
    testbed TEXT NOT NULL, status TEXT NOT NULL CHECK (status IN ('running', 'complete')),
    session_date TEXT NOT NULL, started_at TEXT NOT NULL, completed_at TEXT,
    override_reason TEXT, {_VOID_REF})""",
        "CREATE UNIQUE INDEX sessions_in_force ON sessions (pid, session) WHERE void_id IS NULL",
    ),
    "trials": (
        f"""CREATE TABLE trials (
    id INTEGER PRIMARY KEY AUTOINCREMENT, pid TEXT NOT NULL REFERENCES participants (pid),
    session INTEGER NOT NULL, trial INTEGER NOT NULL, attempt INTEGER NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('trial', 'free_operation')),
    testbed TEXT NOT NULL, mode TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('running', 'complete', 'interrupted', 'replaced')),
    seed INTEGER NOT NULL,
    speed REAL NOT NULL, depth REAL NOT NULL, turn REAL NOT NULL, safety REAL NOT NULL,
    responsiveness REAL NOT NULL,
    outcome TEXT, success INTEGER, fatal INTEGER, time_s REAL, collisions INTEGER, jerk REAL,
    w0 REAL, w1 REAL, w2 REAL, w3 REAL, w4 REAL, w5 REAL,
    path TEXT NOT NULL, salvaged_path TEXT, sha256 TEXT,
    started_at TEXT NOT NULL, finished_at TEXT,
    source TEXT NOT NULL DEFAULT 'session' CHECK (source IN ('session', 'import')),
    source_file TEXT, {_VOID_REF},
    UNIQUE (pid, session, trial, attempt, kind))""",
    ),
    "factor_history": (
        f"""CREATE TABLE factor_history (
    pid TEXT NOT NULL REFERENCES participants (pid), session INTEGER NOT NULL,
    trial INTEGER NOT NULL, source TEXT NOT NULL,
    speed REAL NOT NULL, depth REAL NOT NULL, turn REAL NOT NULL, safety REAL NOT NULL,
    responsiveness REAL NOT NULL, created_at TEXT NOT NULL, {_VOID_REF})""",
        "CREATE UNIQUE INDEX factor_history_in_force ON factor_history (pid, session, trial) "
        "WHERE void_id IS NULL",
    ),
    "surveys": (
        f"""CREATE TABLE surveys (
    pid TEXT NOT NULL REFERENCES participants (pid), session TEXT NOT NULL, item TEXT NOT NULL,
    instrument TEXT NOT NULL, value INTEGER NOT NULL, answered_at TEXT NOT NULL, {_VOID_REF})""",
        "CREATE UNIQUE INDEX surveys_in_force ON surveys (pid, session, item) "
        "WHERE void_id IS NULL",
    ),
    "expert_reference": (_SCHEMA_V2[8],),
    "files": (_SCHEMA_V2[9],),
    "audit": _SCHEMA_V2[10:13],
    "demographics": (
        """CREATE TABLE demographics (
    pid TEXT NOT NULL REFERENCES participants (pid), field TEXT NOT NULL, value TEXT NOT NULL,
    recorded_at TEXT NOT NULL, PRIMARY KEY (pid, field))""",
    ),
    "withdrawals": (
        """CREATE TABLE withdrawals (
    pid TEXT PRIMARY KEY REFERENCES participants (pid), withdrawn_on TEXT NOT NULL,
    reason TEXT NOT NULL, recorded_at TEXT NOT NULL)""",
    ),
    "notes": (
        """CREATE TABLE notes (
    id INTEGER PRIMARY KEY AUTOINCREMENT, pid TEXT NOT NULL REFERENCES participants (pid),
    session INTEGER NOT NULL, text TEXT NOT NULL, created_at TEXT NOT NULL)""",
    ),
}

# Schema 2 -> 3: tables rebuilt (new checks, the void reference, partial unique indexes instead
# of primary keys) with the columns they keep, and tables that are new.
_V2_REBUILT: dict[str, tuple[str, ...]] = {
    "sessions": (
        "pid", "session", "testbed", "status", "session_date", "started_at", "completed_at",
        "override_reason",
    ),
    "trials": (
        "id", "pid", "session", "trial", "attempt", "kind", "testbed", "mode", "status", "seed",
        *FACTOR_NAMES, "outcome", "success", "fatal", "time_s", "collisions", "jerk",
        "w0", "w1", "w2", "w3", "w4", "w5", "path", "salvaged_path", "sha256", "started_at",
        "finished_at",
    ),
    "factor_history": ("pid", "session", "trial", "source", *FACTOR_NAMES, "created_at"),
    "surveys": ("pid", "session", "item", "instrument", "value", "answered_at"),
}  # fmt: skip
_V3_NEW = ("session_voids", "demographics", "withdrawals", "notes")


# The tables schema 2 rebuilds from schema 1 (parents first), with the columns both share.
_V1_TABLES: dict[str, tuple[str, ...]] = {
    "participants": (
        "pid", "robotics_experience", "grp", "alloc_position", "synthetic", "synthetic_seed",
        "enrolled_at", "enrolled_on",
    ),
    "allocation": ("stratum", "position", "grp", "pid"),
    "schedule": ("pid", "session", "planned_date"),
    **_V2_REBUILT,  # the same columns in schema 1 and 2
}  # fmt: skip


def user_version(conn: sqlite3.Connection) -> int:
    return int(conn.execute("PRAGMA user_version").fetchone()[0])


def has_table(conn: sqlite3.Connection, name: str) -> bool:
    row = conn.execute(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (name,)
    ).fetchone()
    return row is not None


def insert_expert(
    conn: sqlite3.Connection,
    r_d: tuple[float, float, float],
    *,
    path: str | None,
    sha256: str | None,
    recorded_at: str,
) -> None:
    conn.execute(
        "INSERT OR REPLACE INTO expert_reference (id, r_d_speed, r_d_depth, r_d_turn, path, "
        "sha256, recorded_at) VALUES (1, ?, ?, ?, ?, ?, ?)",
        (float(r_d[0]), float(r_d[1]), float(r_d[2]), path, sha256, recorded_at),
    )


def _migrate_1_to_2(conn: sqlite3.Connection, path: Path) -> None:
    """Schema 1 (studytool 0.1.0) -> 2, inside the caller's transaction (foreign keys off).

    Every table gets its schema-2 definition (declared foreign keys, checks) and keeps every
    row (named columns; trial ids too, so audit entries still point at their rows). The expert
    r_d moves from the ``"a,b,c"`` string in ``meta`` to ``expert_reference``; ``files`` gets
    ``protocol.yaml`` with the hash ``meta.protocol_sha256`` recorded at ``study init``.
    """
    counts: dict[str, int] = {}
    for table in _V1_TABLES:
        conn.execute(f"ALTER TABLE {table} RENAME TO {table}_v1")
    for stmt in _SCHEMA_V2:
        conn.execute(stmt)
    for table, cols in _V1_TABLES.items():
        names = ", ".join(cols)
        conn.execute(f"INSERT INTO {table} ({names}) SELECT {names} FROM {table}_v1")
        counts[table] = int(conn.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0])
        conn.execute(f"DROP TABLE {table}_v1")
    meta = {r["key"]: r["value"] for r in conn.execute("SELECT key, value FROM meta")}
    raw = meta.get("expert_r_d")
    if raw:
        try:
            a, b, c = (float(v) for v in raw.split(","))
        except ValueError:
            raise RegistryError(
                f"{path}: meta expert_r_d {raw!r} is not three numbers; cannot migrate"
            ) from None
        last = conn.execute("SELECT MAX(ts) FROM audit WHERE action = 'expert_record'").fetchone()[
            0
        ]
        insert_expert(
            conn,
            (a, b, c),
            path=meta.get("expert_path") or None,
            sha256=meta.get("expert_sha256") or None,
            recorded_at=last or meta.get("created") or utc_now(),
        )
    conn.execute("DELETE FROM meta WHERE key IN ('expert_r_d', 'expert_path', 'expert_sha256')")
    if meta.get("protocol_sha256"):
        conn.execute(
            "INSERT INTO files (name, role, sha256, frozen, recorded_at) "
            "VALUES ('protocol.yaml', 'protocol', ?, 1, ?)",
            (meta["protocol_sha256"], meta.get("created") or utc_now()),
        )
    bad = conn.execute("PRAGMA foreign_key_check").fetchall()
    if bad:
        first = bad[0]
        raise RegistryError(
            f"{path}: cannot migrate registry schema 1 to 2: {len(bad)} row(s) of table "
            f"{first[0]!r} refer to a missing {first[2]!r} row; the registry was not changed"
        )
    conn.execute("PRAGMA user_version = 2")
    audit(
        conn,
        "registry_migrate",
        detail={"from": 1, "to": 2, "rows": counts, "expert_r_d": bool(raw)},
    )


def _migrate_2_to_3(conn: sqlite3.Connection, path: Path) -> None:
    """Schema 2 -> 3, inside the caller's transaction (foreign keys off).

    ``participants`` gains ``consent_on`` (NULL: not recorded); ``sessions``, ``trials``,
    ``factor_history`` and ``surveys`` are rebuilt with the reference to ``session_voids`` (and
    ``trials`` with ``source``/``source_file`` and the status ``replaced``), keeping every row
    and every trial id; ``session_voids``, ``demographics``, ``withdrawals`` and ``notes`` are
    new and empty. Nothing is voided, withdrawn or imported by the migration.
    """
    conn.execute("ALTER TABLE participants ADD COLUMN consent_on TEXT")
    for table in _V2_REBUILT:
        conn.execute(f"ALTER TABLE {table} RENAME TO {table}_v2")
    for table in (*_V3_NEW, *_V2_REBUILT):
        for stmt in V3_TABLES[table]:
            conn.execute(stmt)
    counts: dict[str, int] = {}
    for table, cols in _V2_REBUILT.items():
        names = ", ".join(cols)
        conn.execute(f"INSERT INTO {table} ({names}) SELECT {names} FROM {table}_v2")
        counts[table] = int(conn.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0])
        conn.execute(f"DROP TABLE {table}_v2")
    bad = conn.execute("PRAGMA foreign_key_check").fetchall()
    if bad:
        first = bad[0]
        raise RegistryError(
            f"{path}: cannot migrate registry schema 2 to 3: {len(bad)} row(s) of table "
            f"{first[0]!r} refer to a missing {first[2]!r} row; the registry was not changed"
        )
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
    audit(conn, "registry_migrate", detail={"from": 2, "to": 3, "rows": counts})


def create_tables(conn: sqlite3.Connection) -> None:
    """Every table and index of the current schema, and its version (a new registry)."""
    for stmts in V3_TABLES.values():
        for stmt in stmts:
            conn.execute(stmt)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")


def migrate(conn: sqlite3.Connection, path: Path) -> None:
    """Bring the registry at ``path`` from its schema to :data:`SCHEMA_VERSION`, step by step
    (inside the caller's transaction, foreign keys off)."""
    version = user_version(conn)  # another process may have migrated meanwhile
    if version == 0:
        if not has_table(conn, "participants"):
            raise RegistryError(f"{path}: not a study registry (no tables)")
        _migrate_1_to_2(conn, path)
        version = 2
    if version == 2:
        _migrate_2_to_3(conn, path)
