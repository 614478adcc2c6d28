"""The study registry: one SQLite file (``study.sqlite``) per study directory, and all the SQL
of studytool.

Every write is an *intent*, a method named for what happened (``enroll``, ``begin_session``,
``begin_attempt``, ``complete_attempt``, ``record_factors``, ``store_survey``, ...), one
transaction each, with its audit entry in the same transaction. No other module executes SQL;
queries return the typed rows of :mod:`studytool.study.records` (:class:`Participant`,
:class:`TrialRow`, :class:`SessionRow`, ...). The schema, its versions and the migrations are in
:mod:`studytool.study.registry_schema`; these two modules hold every SQL statement of the package
(a test checks that no other module executes SQL). This one is longer than the ~600 lines of
the others (about 1200) on purpose: every intent and query in one place, so a reviewer finds
all database access together.

Opened in WAL mode with ``synchronous=FULL`` (a committed row survives power loss), foreign
keys on, and a busy timeout (several processes, e.g. ``simulate`` workers, write at once).

Schema versions (``PRAGMA user_version``):

* 1 (``user_version`` 0): what studytool 0.1.0 wrote: no foreign keys, the expert r_d as a
  ``"a,b,c"`` string in ``meta``.
* 2: named tables with declared foreign keys (``allocation``, ``schedule``, ``sessions``,
  ``trials``, ``factor_history`` and ``surveys`` reference ``participants``), the expert
  reference typed (``expert_reference``: three REAL columns), the study's configuration files
  (``files``: name, role, sha256, frozen).
* 3: the participant lifecycle: ``participants.consent_on``, ``demographics``,
  ``withdrawals``, ``notes``, ``session_voids`` (``sessions``, ``trials``, ``factor_history``
  and ``surveys`` reference the void that took them out; their uniqueness holds for the rows
  in force, partial unique indexes, so a voided session runs again), imported trials
  (``trials.source`` ``import``, ``source_file``; status ``replaced``).

An older registry is migrated step by step (1 -> 2 -> 3) when it is opened, in one
transaction, each step audited (``registry_migrate``); a registry of a newer schema is refused.
Nothing is ever deleted: withdrawals, voids and replacements are rows with their reason.

Only pseudonymous participant ids are stored: no names, no contact details. The recordings are
the truth; every metric stored here is a copy of a recording's summary.
"""

from __future__ import annotations

import json
import math
import sqlite3
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import date
from pathlib import Path
from typing import Any

from studytool.errors import EnrollmentError, RegistryError
from studytool.study.records import (
    AuditEntry,
    AuditNote,
    ExpertReference,
    ExportRows,
    FactorStep,
    FileEntry,
    FileRecord,
    ImportedTrial,
    Note,
    Participant,
    SessionRow,
    SessionVoid,
    SurveyAnswer,
    Table,
    TrialRow,
)
from studytool.study.registry_schema import (
    SCHEMA_VERSION,
    audit,
    create_tables,
    has_table,
    insert_expert,
    migrate,
    user_version,
    utc_now,
)
from studytool.types import FACTOR_NAMES, Factors, TrialSummary

__all__ = [
    "REGISTRY_NAME",
    "SCHEMA_VERSION",
    "AuditEntry",
    "AuditNote",
    "ExpertReference",
    "ExportRows",
    "FactorStep",
    "FileEntry",
    "FileRecord",
    "ImportedTrial",
    "Note",
    "Participant",
    "Registry",
    "SessionRow",
    "SessionVoid",
    "SurveyAnswer",
    "Table",
    "TrialRow",
    "utc_now",
]

REGISTRY_NAME = "study.sqlite"
BUSY_TIMEOUT_MS = 30_000

_FACTOR_COLS = ", ".join(FACTOR_NAMES)

# -- the registry -------------------------------------------------------------------------------


class Registry:
    """A connection to ``study.sqlite``. Use as a context manager.

    ``create=True`` makes a new registry of the current schema (the file must not hold one);
    otherwise the file must exist, and a schema-1 registry is migrated on opening.
    """

    def __init__(self, study_dir: Path, *, create: bool = False) -> None:
        self.study_dir = Path(study_dir)
        self.path = self.study_dir / REGISTRY_NAME
        if not create and not self.path.is_file():
            raise EnrollmentError(
                f"{self.study_dir}: not a study directory (no {REGISTRY_NAME}); "
                "create it with 'studytool study init'"
            )
        try:
            self._conn = sqlite3.connect(
                self.path, timeout=BUSY_TIMEOUT_MS / 1000, isolation_level=None
            )
        except sqlite3.Error as exc:
            raise RegistryError(f"{self.path}: cannot open the registry ({exc})") from None
        try:
            self._conn.row_factory = sqlite3.Row
            self._conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
            self._conn.execute("PRAGMA journal_mode = WAL")
            self._conn.execute("PRAGMA synchronous = FULL")
            if create:
                self._create()
            else:
                self._upgrade()
            self._conn.execute("PRAGMA foreign_keys = ON")
        except sqlite3.DatabaseError as exc:
            self._conn.close()
            raise RegistryError(f"{self.path}: not a readable study registry ({exc})") from None
        except BaseException:
            self._conn.close()
            raise

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> Registry:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        """An immediate (write-locking) transaction, committed on success."""
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            yield self._conn
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        self._conn.execute("COMMIT")

    _audit = staticmethod(audit)

    def _notes(self, conn: sqlite3.Connection, pid: str | None, notes: Sequence[AuditNote]) -> None:
        for n in notes:
            self._audit(conn, n.action, pid=pid, detail=n.detail, reason=n.reason)

    # -- schema versions -------------------------------------------------------------------
    @property
    def schema_version(self) -> int:
        """The schema of the open registry (always :data:`SCHEMA_VERSION` once opened)."""
        return user_version(self._conn)

    def _create(self) -> None:
        with self._tx() as conn:
            if has_table(conn, "participants"):
                raise EnrollmentError(f"{self.study_dir}: a study already exists here")
            create_tables(conn)

    def _upgrade(self) -> None:
        version = user_version(self._conn)
        if version == SCHEMA_VERSION:
            return
        if version > SCHEMA_VERSION:
            raise RegistryError(
                f"{self.path}: registry schema {version} was written by a newer studytool "
                f"(this version reads schema {SCHEMA_VERSION} and older); upgrade studytool"
            )
        # foreign keys must be off while the tables are rebuilt (the pragma is a no-op inside
        # a transaction); they are checked explicitly before the commit
        self._conn.execute("PRAGMA foreign_keys = OFF")
        with self._tx() as conn:
            migrate(conn, self.path)

    # -- the study ---------------------------------------------------------------------------
    def initialize(
        self,
        *,
        meta: Mapping[str, str],
        allocation: Mapping[str, Sequence[str]],
        files: Iterable[FileEntry] = (),
        detail: Mapping[str, Any],
    ) -> None:
        """A new study: its meta values, the whole allocation sequence (stratum -> groups in
        enrolment order), its configuration files; audited as ``study_init``."""
        with self._tx() as conn:
            conn.executemany(
                "INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", list(meta.items())
            )
            for stratum, seq in allocation.items():
                conn.executemany(
                    "INSERT INTO allocation (stratum, position, grp) VALUES (?, ?, ?)",
                    [(stratum, i, g) for i, g in enumerate(seq)],
                )
            _insert_files(conn, files)
            self._audit(conn, "study_init", detail=detail)

    def meta(self) -> dict[str, str]:
        return {r["key"]: r["value"] for r in self._conn.execute("SELECT key, value FROM meta")}

    def get_meta(self, key: str, default: str | None = None) -> str | None:
        row = self._conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return default if row is None else str(row["value"])

    def begin_simulation(self, *, seed: int, start: date) -> None:
        """Mark the study simulated (``meta.simulated = 1``) with its virtual first day."""
        with self._tx() as conn:
            row = conn.execute("SELECT value FROM meta WHERE key = 'simulated'").fetchone()
            if row is None or row["value"] != "1":
                self._audit(
                    conn, "simulate_start", detail={"seed": seed, "start": start.isoformat()}
                )
            conn.executemany(
                "INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)",
                [("simulated", "1"), ("simulation_start", start.isoformat())],
            )

    def audit(
        self,
        action: str,
        *,
        pid: str | None = None,
        detail: Mapping[str, Any] | None = None,
        reason: str | None = None,
    ) -> None:
        """Append one audit entry on its own (e.g. ``unblind``)."""
        with self._tx() as conn:
            self._audit(conn, action, pid=pid, detail=detail, reason=reason)

    def audit_log(self) -> list[AuditEntry]:
        return [
            AuditEntry(
                id=int(r["id"]),
                ts=r["ts"],
                action=r["action"],
                pid=r["pid"],
                detail=json.loads(r["detail"]),
                reason=r["reason"],
            )
            for r in self._conn.execute(
                "SELECT id, ts, action, pid, detail, reason FROM audit ORDER BY id"
            )
        ]

    # -- configuration files -----------------------------------------------------------------
    def record_files(
        self,
        entries: Iterable[FileEntry],
        *,
        action: str = "files_recorded",
        detail: Mapping[str, Any] | None = None,
    ) -> None:
        """Record (or re-record) configuration files and their hashes, audited as ``action``
        (with ``detail``, default the file names), in one transaction."""
        entries = list(entries)
        with self._tx() as conn:
            _insert_files(conn, entries)
            self._audit(conn, action, detail=detail or {"files": [e.name for e in entries]})

    def files(self) -> dict[str, FileRecord]:
        rows = self._conn.execute(
            "SELECT name, role, sha256, frozen, recorded_at FROM files ORDER BY name"
        )
        return {
            r["name"]: FileRecord(
                name=r["name"],
                role=r["role"],
                sha256=r["sha256"],
                frozen=bool(r["frozen"]),
                recorded_at=r["recorded_at"],
            )
            for r in rows
        }

    def record_file_change(
        self, name: str, sha256: str, *, source: str, reason: str | None
    ) -> None:
        """A changeable file (e.g. the lab profile) was replaced: its new hash and an audit
        entry (``file_change``: name, old and new sha256, source), in one transaction."""
        with self._tx() as conn:
            row = conn.execute("SELECT sha256 FROM files WHERE name = ?", (name,)).fetchone()
            if row is None:
                raise RegistryError(f"{self.path}: no recorded file {name!r}")
            conn.execute(
                "UPDATE files SET sha256 = ?, recorded_at = ? WHERE name = ?",
                (sha256, utc_now(), name),
            )
            self._audit(
                conn,
                "file_change",
                detail={"file": name, "old": row["sha256"], "new": sha256, "source": source},
                reason=reason,
            )

    # -- participants ----------------------------------------------------------------------
    def enroll(
        self,
        pid: str,
        *,
        stratum: str,
        quota: int,
        capacity: int,
        initial_factors: Factors,
        enrolled_on: date,
        synthetic_seed: int | None = None,
        consent_on: date | None = None,
        demographics: Mapping[str, str] | None = None,
    ) -> Participant:
        """Enroll ``pid`` in the next free allocation slot of ``stratum`` (``quota`` slots;
        ``capacity`` participants in the study), with the initial factors as its first
        ``factor_history`` row, the day of consent and the demographics given (validated by
        the caller). Refuses a duplicate id, a full study and a full stratum. The audit entry
        names the demographic fields given, never their values."""
        with self._tx() as conn:
            if conn.execute("SELECT 1 FROM participants WHERE pid = ?", (pid,)).fetchone():
                raise EnrollmentError(
                    f"participant {pid!r} is already enrolled in {self.study_dir}"
                )
            n = int(conn.execute("SELECT COUNT(*) FROM participants").fetchone()[0])
            if n >= capacity:
                raise EnrollmentError(
                    f"the study is full: {n} of {capacity} participants are enrolled"
                )
            slot = conn.execute(
                "SELECT position, grp FROM allocation WHERE stratum = ? AND pid IS NULL "
                "ORDER BY position LIMIT 1",
                (stratum,),
            ).fetchone()
            if slot is None:
                raise EnrollmentError(
                    f"the stratum robotics_experience={stratum} is full "
                    f"({quota} of {quota} enrolled)"
                )
            now = utc_now()
            conn.execute(
                "INSERT INTO participants (pid, robotics_experience, grp, alloc_position, "
                "synthetic, synthetic_seed, enrolled_at, enrolled_on, consent_on) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    pid,
                    stratum,
                    slot["grp"],
                    int(slot["position"]),
                    int(synthetic_seed is not None),
                    synthetic_seed,
                    now,
                    enrolled_on.isoformat(),
                    None if consent_on is None else consent_on.isoformat(),
                ),
            )
            _upsert_demographics(conn, pid, demographics or {}, now)
            conn.execute(
                "UPDATE allocation SET pid = ? WHERE stratum = ? AND position = ?",
                (pid, stratum, slot["position"]),
            )
            _insert_factors(conn, pid, 0, 0, "initial", initial_factors)
            self._audit(
                conn,
                "participant_add",
                pid=pid,
                detail={
                    "stratum": stratum,
                    "synthetic": synthetic_seed is not None,
                    "consent_on": None if consent_on is None else consent_on.isoformat(),
                    "demographics": sorted(demographics or {}),
                },
            )
        return self.participant(pid)

    def participants(self) -> list[Participant]:
        rows = self._conn.execute(f"{_PARTICIPANT_SELECT} ORDER BY p.enrolled_at, p.pid")
        return [_participant(r) for r in rows]

    def participant(self, pid: str) -> Participant:
        row = self._conn.execute(f"{_PARTICIPANT_SELECT} WHERE p.pid = ?", (pid,)).fetchone()
        if row is None:
            known = [p.pid for p in self.participants()]
            hint = f" (enrolled: {', '.join(known)})" if known else " (nobody is enrolled yet)"
            raise EnrollmentError(f"unknown participant {pid!r} in {self.study_dir}{hint}")
        return _participant(row)

    def record_consent(self, pid: str, consent_on: date) -> None:
        """The day ``pid`` gave consent (recorded after enrolment); audited (``consent``)."""
        with self._tx() as conn:
            old = conn.execute("SELECT consent_on FROM participants WHERE pid = ?", (pid,))
            row = old.fetchone()
            if row is None:
                raise EnrollmentError(f"unknown participant {pid!r} in {self.study_dir}")
            conn.execute(
                "UPDATE participants SET consent_on = ? WHERE pid = ?",
                (consent_on.isoformat(), pid),
            )
            self._audit(
                conn,
                "consent",
                pid=pid,
                detail={"consent_on": consent_on.isoformat(), "previous": row["consent_on"]},
            )

    def record_demographics(self, pid: str, values: Mapping[str, str]) -> None:
        """Set demographic fields of ``pid`` (validated by the caller); the audit entry names
        the fields, never the values."""
        with self._tx() as conn:
            _upsert_demographics(conn, pid, values, utc_now())
            self._audit(conn, "demographics", pid=pid, detail={"fields": sorted(values)})

    def demographics(self) -> dict[str, dict[str, str]]:
        """pid -> field -> value, every participant that has any."""
        out: dict[str, dict[str, str]] = {}
        for r in self._conn.execute("SELECT pid, field, value FROM demographics ORDER BY pid"):
            out.setdefault(r["pid"], {})[r["field"]] = r["value"]
        return out

    def withdraw(self, pid: str, *, withdrawn_on: date, reason: str) -> None:
        """``pid`` withdrew from the study: no further sessions; every row stays (the analysis
        decides, by the plan, what of it counts). The allocation slot stays taken. Audited
        (``participant_withdraw``, with the reason)."""
        with self._tx() as conn:
            if conn.execute("SELECT 1 FROM participants WHERE pid = ?", (pid,)).fetchone() is None:
                raise EnrollmentError(f"unknown participant {pid!r} in {self.study_dir}")
            done = conn.execute("SELECT withdrawn_on FROM withdrawals WHERE pid = ?", (pid,))
            prev = done.fetchone()
            if prev is not None:
                raise EnrollmentError(
                    f"participant {pid!r} already withdrew on {prev['withdrawn_on']}"
                )
            conn.execute(
                "INSERT INTO withdrawals (pid, withdrawn_on, reason, recorded_at) "
                "VALUES (?, ?, ?, ?)",
                (pid, withdrawn_on.isoformat(), reason, utc_now()),
            )
            self._audit(
                conn,
                "participant_withdraw",
                pid=pid,
                detail={"withdrawn_on": withdrawn_on.isoformat()},
                reason=reason,
            )

    def enrolled_per_stratum(self) -> dict[str, int]:
        """Stratum -> number of its allocation slots taken."""
        rows = self._conn.execute(
            "SELECT stratum, COUNT(pid) AS n FROM allocation GROUP BY stratum ORDER BY stratum"
        )
        return {r["stratum"]: int(r["n"]) for r in rows}

    # -- schedule ---------------------------------------------------------------------------
    def store_schedule(
        self,
        plan: Iterable[tuple[str, int, date]],
        *,
        start: date,
        country: str | None,
        subdiv: str | None,
    ) -> None:
        """Store the planned dates ``(pid, session, day)`` and the work calendar; audited."""
        with self._tx() as conn:
            conn.executemany(
                "INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)",
                [("country", country or ""), ("subdiv", subdiv or "")],
            )
            conn.executemany(
                "INSERT OR REPLACE INTO schedule (pid, session, planned_date) VALUES (?, ?, ?)",
                [(pid, k, day.isoformat()) for pid, k, day in plan],
            )
            self._audit(
                conn,
                "schedule",
                detail={"start": start.isoformat(), "country": country, "subdiv": subdiv},
            )

    def schedule_of(self, pid: str) -> dict[int, date]:
        rows = self._conn.execute(
            "SELECT session, planned_date FROM schedule WHERE pid = ?", (pid,)
        )
        return {int(r["session"]): date.fromisoformat(r["planned_date"]) for r in rows}

    # -- sessions ---------------------------------------------------------------------------
    def begin_session(
        self,
        pid: str,
        session: int,
        *,
        testbed: str,
        session_date: date,
        override_reason: str | None = None,
        notes: Sequence[AuditNote] = (),
    ) -> None:
        """Session ``session`` of ``pid`` starts (status ``running``, its date fixed), with the
        overrides that allowed it (``notes``) in the same transaction."""
        with self._tx() as conn:
            self._notes(conn, pid, notes)
            conn.execute(
                "INSERT INTO sessions (pid, session, testbed, status, session_date, started_at, "
                "override_reason) VALUES (?, ?, ?, 'running', ?, ?, ?)",
                (pid, session, testbed, session_date.isoformat(), utc_now(), override_reason),
            )
            self._audit(
                conn,
                "session_start",
                pid=pid,
                detail={"session": session, "date": session_date.isoformat()},
            )

    def resume_session(self, pid: str, session: int, *, notes: Sequence[AuditNote] = ()) -> None:
        """A started session is continued (audited, with any override that allowed it)."""
        with self._tx() as conn:
            self._notes(conn, pid, notes)
            self._audit(conn, "session_resume", pid=pid, detail={"session": session})

    def complete_session(self, pid: str, session: int) -> None:
        with self._tx() as conn:
            conn.execute(
                "UPDATE sessions SET status = 'complete', completed_at = ? "
                "WHERE pid = ? AND session = ? AND void_id IS NULL",
                (utc_now(), pid, session),
            )
            self._audit(conn, "session_complete", pid=pid, detail={"session": session})

    def session_row(self, pid: str, session: int) -> SessionRow | None:
        row = self._conn.execute(
            "SELECT pid, session, testbed, status, session_date, started_at, completed_at, "
            "override_reason FROM sessions WHERE pid = ? AND session = ? AND void_id IS NULL",
            (pid, session),
        ).fetchone()
        return None if row is None else _session(row)

    def session_statuses(self, pid: str, n_sessions: int) -> dict[int, str]:
        """Session 1..n -> ``complete``, ``running`` (started, not finished) or ``pending``."""
        out = {k: "pending" for k in range(1, n_sessions + 1)}
        rows = self._conn.execute(
            "SELECT session, status FROM sessions WHERE pid = ? AND void_id IS NULL", (pid,)
        )
        for r in rows:
            out[int(r["session"])] = str(r["status"])
        return out

    def last_completed_session_date(self, pid: str, *, before: int) -> date | None:
        """The latest date of a completed session of ``pid`` numbered below ``before``."""
        row = self._conn.execute(
            "SELECT MAX(session_date) AS d FROM sessions WHERE pid = ? AND status = 'complete' "
            "AND session < ? AND void_id IS NULL",
            (pid, before),
        ).fetchone()
        return None if row["d"] is None else date.fromisoformat(row["d"])

    # -- voided sessions and notes -------------------------------------------------------------
    def void_session(
        self, pid: str, session: int, *, reason: str, survey_keys: Sequence[str]
    ) -> SessionVoid:
        """Take session ``session`` of ``pid`` out: its session row, every attempt (trials and
        free-operation windows), its factor updates and the answers of ``survey_keys`` (the
        session number, and ``final`` after the last session) get the new void's id, in one
        transaction with the audit entry (``session_void``, with the reason). Nothing is
        deleted; the session can run again. Refuses a session with nothing to void and one with
        an unsettled (``running``) attempt."""
        with self._tx() as conn:
            args = (pid, session)
            running = conn.execute(
                "SELECT COUNT(*) FROM trials WHERE pid = ? AND session = ? AND status = 'running' "
                "AND void_id IS NULL",
                args,
            ).fetchone()[0]
            if running:
                raise RegistryError(
                    f"participant {pid!r} session {session}: {running} attempt(s) still running; "
                    "settle them first"
                )
            has_session = conn.execute(
                "SELECT COUNT(*) FROM sessions WHERE pid = ? AND session = ? AND void_id IS NULL",
                args,
            ).fetchone()[0]
            has_trials = conn.execute(
                "SELECT COUNT(*) FROM trials WHERE pid = ? AND session = ? AND void_id IS NULL",
                args,
            ).fetchone()[0]
            if not has_session and not has_trials:
                raise EnrollmentError(
                    f"participant {pid!r} has no session {session} to void (it has not run)"
                )
            now = utc_now()
            cur = conn.execute(
                "INSERT INTO session_voids (pid, session, reason, voided_at) VALUES (?, ?, ?, ?)",
                (pid, session, reason, now),
            )
            void_id = int(cur.lastrowid or 0)
            counts: dict[str, int] = {}
            for table in ("sessions", "trials", "factor_history"):
                c = conn.execute(
                    f"UPDATE {table} SET void_id = ? WHERE pid = ? AND session = ? "
                    "AND void_id IS NULL",
                    (void_id, pid, session),
                )
                counts[table] = c.rowcount
            counts["surveys"] = 0
            for key in survey_keys:
                c = conn.execute(
                    "UPDATE surveys SET void_id = ? WHERE pid = ? AND session = ? "
                    "AND void_id IS NULL",
                    (void_id, pid, key),
                )
                counts["surveys"] += c.rowcount
            self._audit(
                conn,
                "session_void",
                pid=pid,
                detail={"session": session, "void": void_id, "rows": counts},
                reason=reason,
            )
        return SessionVoid(void_id, pid, session, reason, now)

    def voids(self, pid: str | None = None) -> list[SessionVoid]:
        """Every voided session (of ``pid``), oldest first."""
        sql = "SELECT id, pid, session, reason, voided_at FROM session_voids"
        args: tuple[Any, ...] = ()
        if pid is not None:
            sql += " WHERE pid = ?"
            args = (pid,)
        return [
            SessionVoid(int(r["id"]), r["pid"], int(r["session"]), r["reason"], r["voided_at"])
            for r in self._conn.execute(sql + " ORDER BY id", args)
        ]

    def add_note(self, pid: str, session: int, text: str) -> Note:
        """An experimenter's note on a session, with its audit entry (``session_note``, with
        the text), in one transaction."""
        now = utc_now()
        with self._tx() as conn:
            if conn.execute("SELECT 1 FROM participants WHERE pid = ?", (pid,)).fetchone() is None:
                raise EnrollmentError(f"unknown participant {pid!r} in {self.study_dir}")
            cur = conn.execute(
                "INSERT INTO notes (pid, session, text, created_at) VALUES (?, ?, ?, ?)",
                (pid, session, text, now),
            )
            note_id = int(cur.lastrowid or 0)
            self._audit(
                conn,
                "session_note",
                pid=pid,
                detail={"session": session, "note": note_id, "text": text},
            )
        return Note(note_id, pid, session, text, now)

    def notes(self, pid: str | None = None) -> list[Note]:
        sql = "SELECT id, pid, session, text, created_at FROM notes"
        args: tuple[Any, ...] = ()
        if pid is not None:
            sql += " WHERE pid = ?"
            args = (pid,)
        return [
            Note(int(r["id"]), r["pid"], int(r["session"]), r["text"], r["created_at"])
            for r in self._conn.execute(sql + " ORDER BY id", args)
        ]

    # -- trial attempts ---------------------------------------------------------------------
    def begin_attempt(
        self,
        pid: str,
        session: int,
        trial: int,
        *,
        kind: str,
        testbed: str,
        mode: str,
        seed: int,
        factors: Factors,
        path: str,
    ) -> TrialRow:
        """A new attempt (the next attempt number) of a trial or free-operation window starts:
        its row is committed ``running`` before anything is recorded."""
        with self._tx() as conn:
            prev = conn.execute(
                "SELECT MAX(attempt) FROM trials WHERE pid = ? AND session = ? AND trial = ? "
                "AND kind = ?",
                (pid, session, trial, kind),
            ).fetchone()[0]
            cur = conn.execute(
                "INSERT INTO trials (pid, session, trial, attempt, kind, testbed, mode, status, "
                f"seed, {_FACTOR_COLS}, path, started_at) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, 'running', ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    pid,
                    session,
                    trial,
                    int(prev or 0) + 1,
                    kind,
                    testbed,
                    mode,
                    seed,
                    *factors.as_array().tolist(),
                    path,
                    utc_now(),
                ),
            )
            row_id = int(cur.lastrowid or 0)
        return self.trial_row(row_id)

    def complete_attempt(
        self,
        row_id: int,
        summary: TrialSummary,
        *,
        sha256: str,
        action: str = "trial_complete",
        outcome: str | None = None,
    ) -> None:
        """An attempt's recording is final: its outcome (``outcome`` overrides the summary's,
        e.g. ``ended_early``), metrics and sha256, and the status ``complete``, in one
        transaction with the audit entry ``action``."""
        with self._tx() as conn:
            self._complete_locked(conn, row_id, summary, sha256, action, outcome)

    def _complete_locked(
        self,
        conn: sqlite3.Connection,
        row_id: int,
        summary: TrialSummary,
        sha256: str,
        action: str,
        outcome: str | None,
    ) -> sqlite3.Row:
        row: sqlite3.Row | None = conn.execute(
            "SELECT pid, session, trial, path FROM trials WHERE id = ?", (row_id,)
        ).fetchone()
        if row is None:
            raise RegistryError(f"{self.path}: no trial attempt with id {row_id}")
        final_outcome = outcome or summary.outcome
        conn.execute(
            "UPDATE trials SET status = 'complete', outcome = ?, success = ?, fatal = ?, "
            "time_s = ?, collisions = ?, jerk = ?, w0 = ?, w1 = ?, w2 = ?, w3 = ?, w4 = ?, "
            "w5 = ?, sha256 = ?, finished_at = ? WHERE id = ?",
            (*_summary_values(summary, final_outcome), sha256, utc_now(), row_id),
        )
        self._audit(
            conn,
            action,
            pid=row["pid"],
            detail={"row": row_id, "path": row["path"], "outcome": final_outcome},
        )
        return row

    def complete_post_trial(
        self,
        row_id: int,
        summary: TrialSummary,
        *,
        sha256: str,
        outcome: str | None,
        source: str,
        factors: Factors,
    ) -> None:
        """The post-trial window (a free-operation attempt) ended: the attempt ``complete``
        and the factors it leaves in force (``factor_history``; what marks the post-trial step
        done) in one transaction, so an interrupted window leaves neither."""
        with self._tx() as conn:
            row = self._complete_locked(conn, row_id, summary, sha256, "free_op_end", outcome)
            pid, session, trial = row["pid"], int(row["session"]), int(row["trial"])
            _insert_factors(conn, pid, session, trial, source, factors)
            self._audit(
                conn,
                "factors_after_trial",
                pid=pid,
                detail={"session": session, "trial": trial, "source": source, **factors.as_dict()},
            )

    def register_import(
        self, imp: ImportedTrial, summary: TrialSummary, *, reason: str | None
    ) -> TrialRow:
        """A lab trial (an imported bag) becomes the complete attempt of trial ``imp.trial``:
        the next attempt number, source ``import``; the session row is started if it has none;
        a registered trial it replaces (``imp.replace``) becomes ``replaced``. One transaction
        with the audit entry (``trial_import``, with the reason)."""
        with self._tx() as conn:
            has_session = conn.execute(
                "SELECT 1 FROM sessions WHERE pid = ? AND session = ? AND void_id IS NULL",
                (imp.pid, imp.session),
            ).fetchone()
            if has_session is None:
                conn.execute(
                    "INSERT INTO sessions (pid, session, testbed, status, session_date, "
                    "started_at) VALUES (?, ?, ?, 'running', ?, ?)",
                    (imp.pid, imp.session, imp.testbed, imp.session_date.isoformat(), utc_now()),
                )
            if imp.replace is not None:
                c = conn.execute(
                    "UPDATE trials SET status = 'replaced' WHERE id = ? AND status = 'complete'",
                    (imp.replace,),
                )
                if c.rowcount != 1:
                    raise RegistryError(f"{self.path}: trial attempt {imp.replace} is not complete")
            prev = conn.execute(
                "SELECT MAX(attempt) FROM trials WHERE pid = ? AND session = ? AND trial = ? "
                "AND kind = 'trial'",
                (imp.pid, imp.session, imp.trial),
            ).fetchone()[0]
            now = utc_now()
            cur = conn.execute(
                "INSERT INTO trials (pid, session, trial, attempt, kind, testbed, mode, status, "
                f"seed, {_FACTOR_COLS}, outcome, success, fatal, time_s, collisions, jerk, "
                "w0, w1, w2, w3, w4, w5, path, sha256, started_at, finished_at, source, "
                "source_file) VALUES (?, ?, ?, ?, 'trial', ?, ?, 'complete', 0, ?, ?, ?, ?, ?, "
                "?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'import', ?)",
                (
                    imp.pid,
                    imp.session,
                    imp.trial,
                    int(prev or 0) + 1,
                    imp.testbed,
                    imp.mode,
                    *imp.factors.as_array().tolist(),
                    *_summary_values(summary, summary.outcome),
                    imp.path,
                    imp.sha256,
                    now,
                    now,
                    imp.source_file,
                ),
            )
            row_id = int(cur.lastrowid or 0)
            self._audit(
                conn,
                "trial_import",
                pid=imp.pid,
                detail={
                    "row": row_id,
                    "session": imp.session,
                    "trial": imp.trial,
                    "path": imp.path,
                    "bag": imp.source_file,
                    "replaced": imp.replace,
                    "session_started": has_session is None,
                    **imp.factors.as_dict(),
                },
                reason=reason,
            )
        return self.trial_row(row_id)

    def interrupt_attempt(self, row: TrialRow, *, salvaged_path: str | None, how: str) -> None:
        """An attempt did not finish: status and outcome ``interrupted``, the salvaged (or
        moved-aside) file, and how it was settled, in one transaction."""
        with self._tx() as conn:
            conn.execute(
                "UPDATE trials SET status = 'interrupted', outcome = 'interrupted', "
                "salvaged_path = ?, finished_at = ? WHERE id = ?",
                (salvaged_path, utc_now(), row.id),
            )
            self._audit(
                conn,
                "trial_interrupted",
                pid=row.pid,
                detail={
                    "session": row.session,
                    "trial": row.trial,
                    "attempt": row.attempt,
                    "kind": row.kind,
                    "how": how,
                    "salvaged": salvaged_path,
                },
            )

    def trial_row(self, row_id: int) -> TrialRow:
        row = self._conn.execute(f"SELECT {_TRIAL_SELECT} FROM trials WHERE id = ?", (row_id,))
        found = row.fetchone()
        if found is None:
            raise RegistryError(f"{self.path}: no trial attempt with id {row_id}")
        return _trial(found)

    def trial_rows(
        self,
        pid: str | None = None,
        *,
        kind: str = "trial",
        status: str | None = None,
        voided: bool = False,
    ) -> list[TrialRow]:
        """Attempts of ``kind`` (of ``pid``, with ``status``), by pid, session, trial, attempt;
        those of voided sessions only with ``voided``."""
        sql = f"SELECT {_TRIAL_SELECT} FROM trials WHERE kind = ?"
        args: list[Any] = [kind]
        if not voided:
            sql += " AND void_id IS NULL"
        if pid is not None:
            sql += " AND pid = ?"
            args.append(pid)
        if status is not None:
            sql += " AND status = ?"
            args.append(status)
        sql += " ORDER BY pid, session, trial, attempt"
        return [_trial(r) for r in self._conn.execute(sql, args)]

    def completed_trials(self, pid: str) -> list[TrialRow]:
        """Completed game trials of ``pid`` in order (session, trial); one row per trial."""
        return self.trial_rows(pid, kind="trial", status="complete")

    def count_trials(
        self, *, kind: str = "trial", status: str = "complete", mode: str | None = None
    ) -> int:
        """How many attempts of ``kind`` have ``status`` (and ``mode``), all participants."""
        sql = "SELECT COUNT(*) FROM trials WHERE kind = ? AND status = ?"
        args: list[Any] = [kind, status]
        if mode is not None:
            sql += " AND mode = ?"
            args.append(mode)
        return int(self._conn.execute(sql, args).fetchone()[0])

    # -- the post-trial step ----------------------------------------------------------------
    def record_factors(
        self, pid: str, session: int, trial: int, *, source: str, factors: Factors
    ) -> None:
        """The factors after trial ``trial`` of ``session`` (``source``: sc, edit, unchanged);
        the row also marks the post-trial step as done. Audited (``factors_after_trial``)."""
        with self._tx() as conn:
            _insert_factors(conn, pid, session, trial, source, factors)
            self._audit(
                conn,
                "factors_after_trial",
                pid=pid,
                detail={"session": session, "trial": trial, "source": source, **factors.as_dict()},
            )

    def factor_history(self, pid: str) -> list[FactorStep]:
        rows = self._conn.execute(
            f"SELECT session, trial, source, {_FACTOR_COLS} FROM factor_history WHERE pid = ? "
            "AND void_id IS NULL ORDER BY session, trial",
            (pid,),
        )
        return [
            FactorStep(int(r["session"]), int(r["trial"]), r["source"], _factors(r)) for r in rows
        ]

    # -- surveys ----------------------------------------------------------------------------
    def store_survey(self, pid: str, key: str, answers: Sequence[SurveyAnswer]) -> None:
        """All answers of one questionnaire (``key``: the session number, or ``final``) in one
        transaction, replacing any partial set."""
        now = utc_now()
        with self._tx() as conn:
            conn.execute(
                "DELETE FROM surveys WHERE pid = ? AND session = ? AND void_id IS NULL", (pid, key)
            )
            conn.executemany(
                "INSERT INTO surveys (pid, session, item, instrument, value, answered_at) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                [(pid, key, a.item, a.instrument, int(a.value), now) for a in answers],
            )
            self._audit(conn, "survey", pid=pid, detail={"session": key})

    def survey_answers(self, pid: str, key: str) -> dict[str, int]:
        rows = self._conn.execute(
            "SELECT item, value FROM surveys WHERE pid = ? AND session = ? AND void_id IS NULL",
            (pid, key),
        )
        return {r["item"]: int(r["value"]) for r in rows}

    # -- the expert reference ---------------------------------------------------------------
    def store_expert_reference(
        self,
        r_d: tuple[float, float, float],
        *,
        path: str | None,
        sha256: str | None,
        detail: Mapping[str, Any] | None = None,
    ) -> None:
        """r_d of eq. 15 and the demonstration it came from (replaces an earlier one);
        audited as ``expert_record`` with ``detail``."""
        with self._tx() as conn:
            insert_expert(conn, r_d, path=path, sha256=sha256, recorded_at=utc_now())
            self._audit(conn, "expert_record", detail={"r_d": list(r_d), **(detail or {})})

    def expert_reference(self) -> ExpertReference | None:
        row = self._conn.execute(
            "SELECT r_d_speed, r_d_depth, r_d_turn, path, sha256, recorded_at "
            "FROM expert_reference WHERE id = 1"
        ).fetchone()
        if row is None:
            return None
        return ExpertReference(
            r_d=(float(row["r_d_speed"]), float(row["r_d_depth"]), float(row["r_d_turn"])),
            path=row["path"],
            sha256=row["sha256"],
            recorded_at=row["recorded_at"],
        )

    # -- export -----------------------------------------------------------------------------
    def export_rows(self) -> ExportRows:
        """Every participant, settled attempt (game trials only), answer and factor update,
        joined with the participant's group, for the tidy tables of ``study.export``."""
        factors_t = ", ".join(f"t.{n}" for n in FACTOR_NAMES)
        factors_f = ", ".join(f"f.{n}" for n in FACTOR_NAMES)
        return ExportRows(
            meta=self.meta(),
            participants=self._table(
                'SELECT pid AS participant, grp AS "group", robotics_experience, synthetic,'
                " consent_on FROM participants ORDER BY pid"
            ),
            trials=self._table(
                'SELECT t.pid AS participant, p.grp AS "group", t.session, t.trial, t.attempt,'
                " t.testbed, t.outcome, t.success, t.fatal, t.time_s, t.collisions, t.jerk,"
                " t.w0 AS w_abs_0, t.w1 AS w_abs_1, t.w2 AS w_abs_2, t.w3 AS w_abs_3,"
                f" t.w4 AS w_abs_4, t.w5 AS w_abs_5, {factors_t}, t.status, t.path,"
                " t.salvaged_path, t.sha256 AS recording_sha256, t.source, t.source_file,"
                " t.void_id FROM trials t JOIN participants p ON p.pid = t.pid"
                " WHERE t.kind = 'trial' AND t.status != 'running'"
                " ORDER BY t.pid, t.session, t.trial, t.attempt"
            ),
            surveys=self._table(
                'SELECT s.pid AS participant, p.grp AS "group", s.session, s.item,'
                " s.instrument, s.value FROM surveys s JOIN participants p ON p.pid = s.pid"
                " WHERE s.void_id IS NULL ORDER BY s.pid, s.session, s.item"
            ),
            factor_history=self._table(
                'SELECT f.pid AS participant, p.grp AS "group", f.session, f.trial, f.source, '
                f"{factors_f} FROM factor_history f JOIN participants p ON p.pid = f.pid"
                " WHERE f.void_id IS NULL ORDER BY f.pid, f.session, f.trial"
            ),
            demographics=self._table(
                "SELECT pid AS participant, field, value FROM demographics ORDER BY pid, field"
            ),
            withdrawals=self._table(
                "SELECT pid AS participant, withdrawn_on, reason FROM withdrawals ORDER BY pid"
            ),
            voids=self._table(
                "SELECT id AS void_id, pid AS participant, session, reason, voided_at"
                " FROM session_voids ORDER BY id"
            ),
            notes=self._table(
                "SELECT pid AS participant, session, created_at, text FROM notes ORDER BY id"
            ),
            sessions=self._table(
                "SELECT pid AS participant, session, status, session_date, void_id"
                " FROM sessions ORDER BY pid, session, started_at"
            ),
        )

    def _table(self, sql: str) -> Table:
        cur = self._conn.execute(sql)
        cols = tuple(d[0] for d in cur.description)
        return Table(cols, [tuple(r) for r in cur.fetchall()])


# -- helpers ------------------------------------------------------------------------------------

_TRIAL_SELECT = (
    "id, pid, session, trial, attempt, kind, testbed, mode, status, seed, "
    f"{_FACTOR_COLS}, outcome, time_s, collisions, w0, w1, w2, w3, w4, w5, path, "
    "salvaged_path, sha256, source, source_file, void_id"
)

_PARTICIPANT_SELECT = (
    "SELECT p.pid, p.robotics_experience, p.grp, p.alloc_position, p.synthetic, "
    "p.synthetic_seed, p.enrolled_on, p.consent_on, w.withdrawn_on, w.reason AS withdraw_reason "
    "FROM participants p LEFT JOIN withdrawals w ON w.pid = p.pid"
)


def _summary_values(summary: TrialSummary, outcome: str) -> tuple[Any, ...]:
    """outcome, success, fatal, time_s, collisions, jerk, w0..w5 of a summary (NaN -> NULL
    for jerk; a missing wrench component -> NaN)."""
    w = [float(v) for v in summary.mean_abs_wrench][:6]
    w += [math.nan] * (6 - len(w))
    jerk = None if math.isnan(summary.jerk) else float(summary.jerk)
    return (
        outcome,
        int(summary.success),
        int(summary.fatal),
        float(summary.time_s),
        int(summary.collisions),
        jerk,
        *w,
    )


def _upsert_demographics(
    conn: sqlite3.Connection, pid: str, values: Mapping[str, str], now: str
) -> None:
    conn.executemany(
        "INSERT OR REPLACE INTO demographics (pid, field, value, recorded_at) VALUES (?, ?, ?, ?)",
        [(pid, k, str(v), now) for k, v in values.items()],
    )


def _insert_files(conn: sqlite3.Connection, entries: Iterable[FileEntry]) -> None:
    now = utc_now()
    conn.executemany(
        "INSERT OR REPLACE INTO files (name, role, sha256, frozen, recorded_at) "
        "VALUES (?, ?, ?, ?, ?)",
        [(e.name, e.role, e.sha256, int(e.frozen), now) for e in entries],
    )


def _insert_factors(
    conn: sqlite3.Connection, pid: str, session: int, trial: int, source: str, f: Factors
) -> None:
    conn.execute(
        f"INSERT INTO factor_history (pid, session, trial, source, {_FACTOR_COLS}, created_at) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (pid, session, trial, source, *f.as_array().tolist(), utc_now()),
    )


def _participant(r: sqlite3.Row) -> Participant:
    return Participant(
        pid=r["pid"],
        robotics_experience=r["robotics_experience"],
        group=r["grp"],
        alloc_position=int(r["alloc_position"]),
        synthetic=bool(r["synthetic"]),
        synthetic_seed=None if r["synthetic_seed"] is None else int(r["synthetic_seed"]),
        enrolled_on=date.fromisoformat(r["enrolled_on"]),
        consent_on=None if r["consent_on"] is None else date.fromisoformat(r["consent_on"]),
        withdrawn_on=None if r["withdrawn_on"] is None else date.fromisoformat(r["withdrawn_on"]),
        withdraw_reason=r["withdraw_reason"],
    )


def _session(r: sqlite3.Row) -> SessionRow:
    return SessionRow(
        pid=r["pid"],
        session=int(r["session"]),
        testbed=r["testbed"],
        status=r["status"],
        session_date=date.fromisoformat(r["session_date"]),
        started_at=r["started_at"],
        completed_at=r["completed_at"],
        override_reason=r["override_reason"],
    )


def _factors(r: sqlite3.Row) -> Factors:
    return Factors(**{n: float(r[n]) for n in FACTOR_NAMES})


def _trial(r: sqlite3.Row) -> TrialRow:
    w = None if r["w0"] is None else tuple(float(r[f"w{i}"]) for i in range(6))
    return TrialRow(
        id=int(r["id"]),
        pid=r["pid"],
        session=int(r["session"]),
        trial=int(r["trial"]),
        attempt=int(r["attempt"]),
        kind=r["kind"],
        testbed=r["testbed"],
        mode=r["mode"],
        status=r["status"],
        seed=int(r["seed"]),
        factors=_factors(r),
        outcome=r["outcome"],
        time_s=r["time_s"],
        collisions=r["collisions"],
        mean_abs_wrench=w,
        path=r["path"],
        salvaged_path=r["salvaged_path"],
        sha256=r["sha256"],
        source=r["source"],
        source_file=r["source_file"],
        void_id=None if r["void_id"] is None else int(r["void_id"]),
    )
