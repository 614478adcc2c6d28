"""The registry: schema 3 (declared foreign keys, typed expert reference, files, lifecycle
tables), the migrations of a study made by 0.1.0 and of a schema-2 study (the committed
fixtures), intents as single transactions."""

from __future__ import annotations

import io
import shutil
import sqlite3
from datetime import date
from pathlib import Path
from typing import Any

import pytest
from rich.console import Console
from study_helpers import REPO, execute, rows, tiny_protocol, write_protocol

from studytool.errors import RegistryError
from studytool.study import SessionOptions, Synthetic, run_session
from studytool.study.registry import SCHEMA_VERSION, FileEntry, Registry
from studytool.study.studydir import enroll, init_study, open_study
from studytool.types import TrialSummary

FIXTURE = REPO / "tests" / "fixtures" / "study-v1"
FIXTURE_V2 = REPO / "tests" / "fixtures" / "study-v2"
TABLES = ("participants", "allocation", "schedule", "sessions", "trials", "factor_history")


def _copy_fixture(tmp_path: Path, fixture: Path = FIXTURE) -> Path:
    d = tmp_path / fixture.name
    shutil.copytree(fixture, d)
    return d


def _columns(d: Path, table: str) -> list[str]:
    return [r["name"] for r in rows(d, f"PRAGMA table_info({table})")]


def _dump(
    d: Path, table: str, order: str, columns: list[str] | None = None
) -> list[tuple[Any, ...]]:
    cols = ", ".join(columns) if columns else "*"
    return [tuple(r) for r in rows(d, f"SELECT {cols} FROM {table} ORDER BY {order}")]


def _user_version(d: Path) -> int:
    return int(rows(d, "PRAGMA user_version")[0][0])


ORDER = {
    "participants": "pid",
    "allocation": "stratum, position",
    "schedule": "pid, session",
    "sessions": "pid, session",
    "trials": "id",
    "factor_history": "pid, session, trial",
    "surveys": "pid, session, item",
    "audit": "id",
}


def _schema_sql(d: Path) -> dict[str, str]:
    """name -> normalised CREATE statement of every table, index and trigger."""
    got = rows(d, "SELECT name, sql FROM sqlite_master WHERE sql IS NOT NULL ORDER BY name")
    return {r["name"]: " ".join(r["sql"].split()) for r in got}


def test_a_study_made_by_0_1_0_is_migrated_keeping_every_row_then_runs_its_next_session(
    tmp_path: Path,
) -> None:
    d = _copy_fixture(tmp_path)
    assert _user_version(d) == 0
    old_columns = {t: _columns(d, t) for t in ORDER}
    before = {t: _dump(d, t, o) for t, o in ORDER.items()}
    meta_before = {r["key"]: r["value"] for r in rows(d, "SELECT * FROM meta")}
    assert len(before["participants"]) == 3 and len(before["trials"]) == 8  # the fixture

    with open_study(d) as study:  # opening migrates
        assert study.registry.schema_version == SCHEMA_VERSION == 3
        ref = study.registry.expert_reference()
        files = study.registry.files()
    assert _user_version(d) == 3
    for table, order in ORDER.items():
        after = _dump(d, table, order, old_columns[table])
        if table == "audit":  # append-only: the old entries, then the migrations'
            assert after[: len(before["audit"])] == before["audit"]
            m12, m23, upgrade = after[len(before["audit"]) :]
            assert (m12[2], m23[2]) == ("registry_migrate", "registry_migrate")
            assert '"from": 1' in m12[4] and '"from": 2' in m23[4] and '"to": 3' in m23[4]
            assert upgrade[2] == "configuration_upgrade"  # the files 0.1.0 did not freeze
        else:
            assert after == before[table], table
    # nothing of the lifecycle is invented: no consent, no void, no withdrawal, no import
    assert rows(d, "SELECT COUNT(*) FROM participants WHERE consent_on IS NOT NULL")[0][0] == 0
    assert rows(d, "SELECT COUNT(*) FROM trials WHERE void_id IS NOT NULL")[0][0] == 0
    assert rows(d, "SELECT COUNT(*) FROM trials WHERE source != 'session'")[0][0] == 0
    for table in ("session_voids", "withdrawals", "demographics", "notes"):
        assert rows(d, f"SELECT COUNT(*) FROM {table}")[0][0] == 0
    # the r_d string became three REAL columns; the meta keys moved out, the rest stayed
    assert ref is not None and ref.r_d == (0.05, 0.09, 0.02) and ref.path is None
    assert rows(d, "SELECT typeof(r_d_speed) AS t FROM expert_reference")[0]["t"] == "real"
    meta_after = {r["key"]: r["value"] for r in rows(d, "SELECT * FROM meta")}
    assert meta_after == {k: v for k, v in meta_before.items() if k != "expert_r_d"}
    assert files["protocol.yaml"].sha256 == meta_before["protocol_sha256"]
    assert files["protocol.yaml"].frozen and files["protocol.yaml"].role == "protocol"
    # a migrated registry has exactly the schema of a new one
    proto = write_protocol(tmp_path / "p.yaml", tiny_protocol(sessions=2, trials=2))
    init_study(tmp_path / "fresh", protocol_path=proto).close()
    assert _schema_sql(d) == _schema_sql(tmp_path / "fresh")
    # and it goes on: P02 (teleop) and P03 (sc_user) run session 2; P01 is done
    for pid in ("P02", "P03"):
        result = run_session(
            d,
            pid,
            options=SessionOptions(
                editor=Synthetic(), survey=Synthetic(), live=False, today=date(2026, 11, 4)
            ),
            console=Console(file=io.StringIO()),
        )
        assert (result.session, result.trials_run, result.complete) == (2, 2, True)
    done = rows(d, "SELECT pid, session, trial, id FROM trials WHERE status = 'complete'")
    assert len(done) == 12 and max(r["id"] for r in done) == 12  # ids continue after 8
    assert rows(d, "SELECT COUNT(*) FROM surveys WHERE session = 'final'")[0][0] > 0
    # opening again does not migrate twice
    with open_study(d):
        pass
    migrations = rows(d, "SELECT * FROM audit WHERE action = 'registry_migrate'")
    assert len(migrations) == 2  # 1 -> 2 and 2 -> 3, once each


def test_a_schema_2_study_is_migrated_to_3_keeping_every_row_then_runs_and_voids(
    tmp_path: Path,
) -> None:
    d = _copy_fixture(tmp_path, FIXTURE_V2)
    assert _user_version(d) == 2
    old_columns = {t: _columns(d, t) for t in ORDER}
    before = {t: _dump(d, t, o) for t, o in ORDER.items()}
    assert len(before["participants"]) == 3 and len(before["trials"]) == 8  # the fixture
    with open_study(d) as study:
        assert study.registry.schema_version == 3
    for table, order in ORDER.items():
        after = _dump(d, table, order, old_columns[table])
        if table == "audit":
            assert after[: len(before["audit"])] == before["audit"]
            (m23,) = after[len(before["audit"]) :]  # a schema-2 study needs no config upgrade
            assert m23[2] == "registry_migrate" and '"from": 2' in m23[4]
        else:
            assert after == before[table], table
    # the new columns have their neutral values
    assert {r[0] for r in rows(d, "SELECT source FROM trials")} == {"session"}
    assert rows(d, "SELECT COUNT(*) FROM sessions WHERE void_id IS NOT NULL")[0][0] == 0
    proto = write_protocol(tmp_path / "p.yaml", tiny_protocol(sessions=2, trials=2))
    init_study(tmp_path / "fresh", protocol_path=proto).close()
    assert _schema_sql(d) == _schema_sql(tmp_path / "fresh")
    # the lifecycle works on the migrated study: void P01's session 2, then it runs again
    with open_study(d) as study:
        v = study.registry.void_session(
            "P01", 2, reason="wrong testbed", survey_keys=["2", "final"]
        )
        assert study.registry.session_row("P01", 2) is None
        assert [r.session for r in study.registry.completed_trials("P01")] == [1, 1]
    result = run_session(
        d,
        "P01",
        options=SessionOptions(
            editor=Synthetic(), survey=Synthetic(), live=False, today=date(2026, 11, 6)
        ),
        console=Console(file=io.StringIO()),
    )
    assert (result.session, result.trials_run, result.complete) == (2, 2, True)
    voided = rows(d, "SELECT attempt, path FROM trials WHERE void_id = ?", (v.id,))
    rerun = rows(d, "SELECT attempt, path FROM trials WHERE pid = 'P01' AND session = 2 "
                 "AND void_id IS NULL AND kind = 'trial'")  # fmt: skip
    assert [r["attempt"] for r in voided] == [1, 1] and [r["attempt"] for r in rerun] == [2, 2]
    # the voided files are where they were; the re-run went to s2-r2
    assert all((d / r["path"]).is_file() and "/s2/" in r["path"] for r in voided)
    assert all("/s2-r2/" in r["path"] and (d / r["path"]).is_file() for r in rerun)


def test_a_migration_that_fails_leaves_the_old_registry_as_it_was(tmp_path: Path) -> None:
    d = _copy_fixture(tmp_path)
    execute(d, "UPDATE meta SET value = '0.05;0.09' WHERE key = 'expert_r_d'")
    snapshot = list(sqlite3.connect(d / "study.sqlite").iterdump())
    with pytest.raises(RegistryError, match=r"expert_r_d '0.05;0.09' is not three numbers"):
        Registry(d)
    assert _user_version(d) == 0
    assert list(sqlite3.connect(d / "study.sqlite").iterdump()) == snapshot


def test_a_registry_of_a_newer_schema_is_refused(tmp_path: Path) -> None:
    d = _copy_fixture(tmp_path)
    execute(d, "PRAGMA user_version = 7")
    with pytest.raises(RegistryError, match="schema 7 was written by a newer studytool"):
        Registry(d)


def _study(tmp_path: Path) -> Path:
    proto = write_protocol(
        tmp_path / "p.yaml",
        tiny_protocol(groups={"teleop": 1}, strata={"yes": 1}, sessions=1, trials=1),
    )
    d = tmp_path / "s"
    with init_study(d, protocol_path=proto, seed=3) as study:
        enroll(study, "P1", robotics_experience="yes", today=date(2026, 5, 4))
    return d


def test_every_participant_table_declares_its_foreign_key_and_sqlite_enforces_it(
    tmp_path: Path,
) -> None:
    d = _study(tmp_path)
    voidable = {"sessions", "trials", "factor_history", "surveys"}
    for table in (*TABLES[1:], "surveys", "session_voids", "demographics", "withdrawals", "notes"):
        fks = rows(d, f"PRAGMA foreign_key_list({table})")
        expected = {("participants", "pid", "pid")}
        if table in voidable:
            expected.add(("session_voids", "void_id", "id"))
        assert {(r["table"], r["from"], r["to"]) for r in fks} == expected, table
    with Registry(d) as reg, pytest.raises(sqlite3.IntegrityError, match="FOREIGN KEY"):
        reg.record_factors("NOBODY", 1, 1, source="edit", factors=reg.factor_history("P1")[0][3])


def _trace(reg: Registry) -> list[str]:
    seen: list[str] = []
    reg._conn.set_trace_callback(seen.append)
    return seen


def test_an_outcome_and_the_completion_are_one_transaction(tmp_path: Path) -> None:
    d = _study(tmp_path)
    with Registry(d) as reg:
        row = reg.begin_attempt(
            "P1",
            1,
            1,
            kind="free_operation",
            testbed="tiny",
            mode="teleop",
            seed=1,
            factors=reg.factor_history("P1")[0].factors,
            path="recordings/P1/s1/free-t1.mcap",
        )
        summary = TrialSummary(
            outcome="interrupted",
            time_s=0.5,
            collisions=0,
            fatal=False,
            jerk=1.0,
            mean_abs_wrench=(0.0,) * 6,
            factors=row.factors,
            alpha=(),
            mode="teleop",
            n_ticks=50,
            rate_hz=100.0,
        )
        seen = _trace(reg)
        reg.complete_attempt(
            row.id, summary, sha256="ab" * 32, action="free_op_end", outcome="ended_early"
        )
    assert [s for s in seen if s.startswith(("BEGIN", "COMMIT"))] == ["BEGIN IMMEDIATE", "COMMIT"]
    writes = [s for s in seen if s.startswith(("UPDATE", "INSERT"))]
    assert [w.split()[0] + " " + w.split()[1] for w in writes] == [
        "UPDATE trials",
        "INSERT INTO",
    ]  # the row (outcome + status together), then its audit entry
    (got,) = rows(d, "SELECT status, outcome, sha256 FROM trials")
    assert tuple(got) == ("complete", "ended_early", "ab" * 32)


def test_files_are_recorded_and_a_change_is_audited_in_the_same_transaction(
    tmp_path: Path,
) -> None:
    d = _study(tmp_path)
    with Registry(d) as reg:
        assert "protocol.yaml" in reg.files()  # recorded at study init
        reg.record_files([FileEntry("lab-profile.yaml", "lab-profile", "1" * 64, frozen=False)])
        seen = _trace(reg)
        reg.record_file_change("lab-profile.yaml", "2" * 64, source="set-lab-profile", reason="ip")
        seen = list(seen)  # the change only
        files = reg.files()
        with pytest.raises(RegistryError, match=r"no recorded file 'nope\.yaml'"):
            reg.record_file_change("nope.yaml", "3" * 64, source="x", reason="y")
    assert [s for s in seen if s.startswith(("BEGIN", "COMMIT"))] == ["BEGIN IMMEDIATE", "COMMIT"]
    assert files["lab-profile.yaml"].sha256 == "2" * 64 and not files["lab-profile.yaml"].frozen
    (change,) = rows(d, "SELECT * FROM audit WHERE action = 'file_change'")
    assert change["reason"] == "ip" and '"old": "' + "1" * 64 in change["detail"]


def test_no_module_outside_the_registry_executes_sql() -> None:
    pkg = REPO / "studytool"
    offenders = [
        str(p.relative_to(REPO))
        for p in pkg.rglob("*.py")
        if p.name not in ("registry.py", "registry_schema.py")
        and (".execute(" in p.read_text() or "import sqlite3" in p.read_text())
    ]
    assert offenders == []
