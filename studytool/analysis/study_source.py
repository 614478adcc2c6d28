"""A study directory as analysis input: registry tables + metrics recomputed from recordings.

The recordings are the truth (``docs/architecture.md``): each completed trial's file is hashed
(sha256), its metrics are recomputed with :func:`studytool.analysis.metrics.trial_metrics` and
cached in ``<cache_dir>/trial-metrics.json`` keyed by that hash, so a second run reads no
recording that has not changed. A hash that differs from the registry's, a missing file and an
interrupted attempt are reported (provenance notes, exclusions), never dropped silently."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from studytool.analysis.data import (
    ControllerUse,
    Exclusion,
    Provenance,
    Recording,
    StudyData,
    empty_surveys,
    validate_surveys,
    validate_trials,
)
from studytool.analysis.lifecycle import read_lifecycle, split_voided
from studytool.analysis.metrics import METRICS_VERSION, TrialMetrics, recording_metrics
from studytool.errors import AnalysisError, RecordingError
from studytool.fileio import file_sha256
from studytool.types import FACTOR_NAMES

CACHE_NAME = "trial-metrics.json"
PAPER_INSTRUMENTS = frozenset({"post_session", "final", ""})


def _load_cache(path: Path) -> dict[str, dict[str, object]]:
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(raw, dict) or raw.get("version") != METRICS_VERSION:
        return {}
    entries = raw.get("entries")
    return entries if isinstance(entries, dict) else {}


def _save_cache(path: Path, entries: dict[str, dict[str, object]]) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"version": METRICS_VERSION, "entries": entries}), "utf-8")
        os.replace(tmp, path)
    except OSError:
        return  # a cache that cannot be written only costs time on the next run


@dataclass(frozen=True)
class _Design:
    """What the protocol says the study should hold (for the report's "what is missing")."""

    item_texts: tuple[tuple[str, str], ...] = ()
    planned: tuple[tuple[str, int], ...] = ()
    sessions: int = 0
    trials_per_session: int = 0


def _design(protocol: Any) -> _Design:
    texts: dict[str, str] = {}
    for item in (*protocol.post_session, *protocol.final):
        texts.setdefault(item.id, item.text)
    for inst in protocol.instruments:
        for item in inst.items:
            texts.setdefault(f"{inst.name}:{item.id}", item.text)
    return _Design(
        item_texts=tuple(texts.items()),
        planned=tuple((g.name, g.size) for g in protocol.groups),
        sessions=int(protocol.sessions),
        trials_per_session=int(protocol.trials_per_session),
    )


def _configuration(
    study_dir: Path, use: dict[str, list[Any]], notes: list[str]
) -> tuple[
    tuple[tuple[str, str, str], ...],
    tuple[ControllerUse, ...],
    tuple[tuple[str, str, str], ...],
    _Design,
]:
    """The study's configuration files and the controller configurations its recordings name.

    Each recording names the sha256 of the resolved controller configuration it ran; the study
    directory resolves its controller file on each testbed, which gives the parameters of every
    hash that still matches. A hash the study no longer resolves to is listed without them.
    """
    from studytool.control.config import params_as_dict, params_sha256
    from studytool.study.registry import REGISTRY_NAME
    from studytool.study.studydir import open_study

    if not (study_dir / REGISTRY_NAME).is_file():  # registry tables given another way
        return (), (), (), _Design()
    with open_study(study_dir) as study:
        design = _design(study.protocol)
        files = tuple((f.name, f.role, f.sha256) for f in study.registry.files().values())
        testbeds = dict.fromkeys([*study.protocol.testbeds, study.protocol.expert_testbed])
        resolved = {}
        for tb in testbeds:
            params = study.config.controller_params(tb)
            resolved[params_sha256(params)] = params_as_dict(params)
        name = study.config.controller.name
        demographics = tuple((f.id, f.text, f.kind) for f in study.protocol.enrolment.demographics)
    out: list[ControllerUse] = []
    for sha, (count, tbs) in sorted(use.items()):
        if not sha:
            notes.append(
                f"{count} recording(s) name no controller configuration (made before "
                "studytool 0.2, which ran built-in defaults)"
            )
            continue
        out.append(
            ControllerUse(
                sha256=sha,
                name=name if sha in resolved else "",
                testbeds=tuple(sorted(tbs)),
                recordings=int(count),
                params=resolved.get(sha, {}),
            )
        )
    return files, tuple(out), demographics, design


def _cached(cache: dict[str, dict[str, object]], sha: str) -> TrialMetrics | None:
    entry = cache.get(sha)
    if entry is None:
        return None
    try:
        return TrialMetrics.from_dict(entry)
    except (KeyError, TypeError, ValueError, AnalysisError):
        return None


def _compute(
    todo: dict[str, Path],
    *,
    workers: int,
    progress: Callable[[str, int, int], None] | None,
    total: int,
    done: int,
) -> dict[str, TrialMetrics | str]:
    """sha256 -> the metrics of each file (or the reason it cannot be read), on ``workers``
    processes when there are enough files to pay for starting them."""
    out: dict[str, TrialMetrics | str] = {}
    step = progress or (lambda stage, d, t: None)
    step("recordings", done, total)
    items = list(todo.items())

    def one(sha: str, result: TrialMetrics | str) -> None:
        nonlocal done
        out[sha] = result
        done += 1
        step("recordings", done, total)

    if workers > 1 and len(items) >= 16:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {sha: pool.submit(_metrics_or_error, str(path)) for sha, path in items}
            for sha, f in futures.items():
                one(sha, f.result())
    else:
        for sha, path in items:
            one(sha, _metrics_or_error(str(path)))
    return out


def _metrics_or_error(path: str) -> TrialMetrics | str:
    try:
        return recording_metrics(path)
    except RecordingError as exc:
        return str(exc)


def load_study(
    study_dir: Path,
    *,
    cache_dir: Path | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    workers: int | None = None,
) -> StudyData:
    """Read a study directory into :class:`StudyData` (metrics from the recordings).

    ``cache_dir`` defaults to ``<study_dir>/analysis-cache``. Recordings not in the cache are
    read on ``workers`` processes (default: up to 2, the cores there are).
    """
    if workers is None:
        workers = min(2, os.cpu_count() or 1)
    from studytool.study.export import study_tables

    study_dir = Path(study_dir)
    tables = study_tables(study_dir)
    meta = tables.meta
    cache_path = (cache_dir or study_dir / "analysis-cache") / CACHE_NAME
    cache = _load_cache(cache_path)
    used: dict[str, dict[str, object]] = {}
    exclusions: list[Exclusion] = []
    notes: list[str] = [f"study directory {study_dir}"]
    recordings: list[Recording] = []

    # voided sessions and replaced trials never count (their files stay on disk)
    trials, lifecycle_exclusions = split_voided(tables)
    exclusions.extend(lifecycle_exclusions)
    interrupted = trials[trials["interrupted"].astype(bool)]
    for _, r in interrupted.iterrows():
        exclusions.append(
            Exclusion(
                str(r["participant"]),
                int(r["session"]),
                int(r["trial"]),
                "all analyses",
                f"attempt {int(r['attempt'])} was interrupted (re-run as a later attempt)",
            )
        )
    done = trials[~trials["interrupted"].astype(bool)].reset_index(drop=True)
    experience = dict(
        zip(
            tables.participants["participant"],
            tables.participants["robotics_experience"],
            strict=True,
        )
    )
    rows: list[dict[str, object]] = []
    mismatched: list[str] = []
    recomputed = 0
    simulated_recordings = 0
    controller_use: dict[str, list[Any]] = {}
    total = len(done)
    # Pass 1: hash every recording; pass 2: the metrics of the files not in the cache, read
    # with only the columns the metrics need, in parallel; pass 3: the rows, in order.
    # (hashlib releases the GIL: ``workers`` threads hash that many files at once)
    from concurrent.futures import ThreadPoolExecutor

    rels = [str(r["recording"] or "") for _, r in done.iterrows()]
    paths = [study_dir / rel if rel and (study_dir / rel).is_file() else None for rel in rels]
    with ThreadPoolExecutor(max_workers=max(1, workers)) as hashers:
        hashes = list(hashers.map(lambda p: "" if p is None else file_sha256(p), paths))
    located: list[tuple[str, Path, str] | None] = [
        None if p is None else (rel, p, sha)
        for rel, p, sha in zip(rels, paths, hashes, strict=True)
    ]
    todo: dict[str, Path] = {}
    for loc in located:
        if loc is not None and _cached(cache, loc[2]) is None:
            todo.setdefault(loc[2], loc[1])
    fresh = _compute(todo, workers=workers, progress=progress, total=total, done=total - len(todo))
    for i, (_, r) in enumerate(done.iterrows()):
        pid, session, trial = str(r["participant"]), int(r["session"]), int(r["trial"])
        where = f"participant {pid} session {session} trial {trial}"
        loc = located[i]
        if loc is None:
            rel = str(r["recording"] or "")
            exclusions.append(
                Exclusion(
                    pid,
                    session,
                    trial,
                    "all analyses",
                    f"recording missing ({rel or 'no path in the registry'})",
                )
            )
            continue
        rel, _, sha = loc
        if r["recording_sha256"] and sha != r["recording_sha256"]:
            mismatched.append(f"{where} ({rel})")
        recordings.append(Recording(pid, session, trial, rel, sha))
        got = _cached(cache, sha) or fresh.get(sha)
        if isinstance(got, str) or got is None:
            exclusions.append(Exclusion(pid, session, trial, "all analyses", f"unreadable: {got}"))
            continue
        metrics = got
        if sha in todo:
            recomputed += 1
            del todo[sha]
        used[sha] = metrics.as_dict()
        simulated_recordings += int(metrics.simulated)
        named = controller_use.setdefault(metrics.controller_sha256, [0, set()])
        named[0] += 1
        named[1].add(str(r["testbed"]))
        if metrics.interrupted:
            exclusions.append(
                Exclusion(pid, session, trial, "all analyses", "the recording says interrupted")
            )
            continue
        row: dict[str, object] = {
            "participant": pid,
            "group": str(r["group"]),
            "session": session,
            "trial": trial,
            "success": metrics.success,
            "fatal": metrics.fatal,
            "time_s": metrics.time_s,
            "collisions": metrics.collisions,
            "jerk": metrics.jerk,
            "robotics_experience": experience.get(pid),
            "wrench_n": metrics.wrench_n,
        }
        for f in FACTOR_NAMES:
            v = r[f]
            row[f] = (
                float(v)
                if v is not None and not (isinstance(v, float) and math.isnan(v))
                else math.nan
            )
        rows.append(row)
    if progress is not None:
        progress("recordings", total, total)
    if not rows:
        raise AnalysisError(f"{study_dir}: no completed trial recordings to analyse")
    _save_cache(cache_path, used)
    notes.append(
        f"metrics recomputed from {recomputed} recording(s), {len(recordings) - recomputed}"
        f" from the cache ({cache_path})"
    )
    if mismatched:
        notes.append(
            "recording hash differs from the registry (the file was analysed as it is now): "
            + "; ".join(mismatched)
        )
    # Simulated if the registry says so, or any participant is synthetic, or any recording's
    # metadata says simulated (e.g. a real participant's session run on the sim backend).
    parts = tables.participants
    simulated = (
        bool(meta.get("simulated", False))
        or bool("simulated" in parts.columns and parts["simulated"].astype(bool).any())
        or simulated_recordings > 0
    )
    if simulated_recordings and not meta.get("simulated", False):
        notes.append(
            f"{simulated_recordings} recording(s) say simulated (sim backend or synthetic"
            " participant): the data are marked simulated"
        )
    files, controllers, fields, design = _configuration(study_dir, controller_use, notes)
    trials_df = validate_trials(pd.DataFrame(rows), where=f"{study_dir} (registry + recordings)")
    groups = dict(zip(trials_df["participant"], trials_df["group"], strict=True))
    s = tables.surveys
    if s.empty:
        surveys = empty_surveys()
    else:
        s = s.copy()
        if "instrument" in s.columns:
            inst = s["instrument"].fillna("").astype(str)
            other = ~inst.isin(PAPER_INSTRUMENTS)
            s.loc[other, "item"] = inst[other] + ":" + s.loc[other, "item"].astype(str)
        s = s[s["participant"].astype(str).isin(groups)]
        surveys = validate_surveys(
            s[["participant", "group", "session", "item", "value"]],
            where=f"{study_dir} surveys",
            participants=groups,
        )
    hist_all = tables.factor_history
    hist = None if hist_all.empty else hist_all[hist_all["participant"].astype(str).isin(groups)]
    return StudyData(
        trials=trials_df,
        surveys=surveys,
        provenance=Provenance(
            source=str(study_dir),
            kind="study",
            simulated=simulated,
            study_id=str(meta.get("study_id", "")),
            protocol_sha256=str(meta.get("protocol_sha256", "")),
            seed=int(meta["seed"]) if meta.get("seed") is not None else None,
            recordings=tuple(recordings),
            notes=tuple(notes),
            config_files=files,
            controllers=controllers,
            item_texts=design.item_texts,
            planned=design.planned,
            planned_sessions=design.sessions,
            planned_trials_per_session=design.trials_per_session,
        ),
        exclusions=tuple(exclusions),
        factor_history=hist,
        lifecycle=read_lifecycle(tables, fields=fields),
    )
