"""Participant commands: participant add/consent/withdraw/list, and schedule. Thin wrappers
over :mod:`studytool.study` (docs/study.md)."""

from __future__ import annotations

import json
from datetime import date
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from studytool.cli.common import DirArg, PidArg, parse_date

participant_app = typer.Typer(
    help="Enroll and list participants.\n\nExample: studytool participant add data/s1 P01 "
    "--robotics-experience no",
    no_args_is_help=True,
)


@participant_app.command("add")
def participant_add(
    study_dir: DirArg,
    pid: PidArg,
    robotics_experience: Annotated[
        str, typer.Option("--robotics-experience", help="yes or no (the allocation stratum).")
    ],
    consent: Annotated[
        bool, typer.Option("--consent", help="Consent was given today (recorded).")
    ] = False,
    consent_date: Annotated[
        str | None,
        typer.Option("--consent-date", help="Consent was given on this day (YYYY-MM-DD)."),
    ] = None,
    demographic: Annotated[
        list[str] | None,
        typer.Option(
            "--demographic",
            "-D",
            help="KEY=VALUE of a demographic the protocol declares (repeatable), e.g. age=27.",
        ),
    ] = None,
    prompt: Annotated[
        bool | None,
        typer.Option(
            "--prompt/--no-prompt",
            help="Ask for the demographics not given (default: at an interactive terminal).",
        ),
    ] = None,
) -> None:
    """Enroll a participant (stratified, concealed allocation; the group is not shown), with
    the day of consent and the demographics the protocol declares (shown only unblinded).

    Example: studytool participant add data/s1 P01 --robotics-experience yes --consent -D age=27
    -D gender=female -D handedness=right
    """
    import sys

    from studytool.study.enrolment import ask_demographics, parse_demographic_items
    from studytool.study.studydir import enroll, open_study, parse_experience

    stratum = parse_experience(robotics_experience)
    given = parse_demographic_items(demographic or [])
    day = date.today()
    consent_on = parse_date(consent_date, "--consent-date") or (day if consent else None)
    with open_study(study_dir) as study:
        spec = study.protocol.enrolment
        spec.validate(given)  # a typo fails before anything is asked
        if prompt if prompt is not None else sys.stdin.isatty():
            given = ask_demographics(spec, given, ask=input, say=typer.echo)
        p = enroll(
            study,
            pid,
            robotics_experience=stratum,
            today=day,
            consent_on=consent_on,
            demographics=given,
        )
        consent_txt = f"consent {p.consent_on}" if p.consent_on else "no consent recorded"
        n_demo = len(spec.validate(given))
        typer.echo(
            f"enrolled {p.pid} (robotics experience: {p.robotics_experience}; {consent_txt}; "
            f"{n_demo} of {len(spec.demographics)} demographics)"
        )


@participant_app.command("consent")
def participant_consent(
    study_dir: DirArg,
    pid: PidArg,
    on: Annotated[
        str | None, typer.Option("--date", help="Day of consent (YYYY-MM-DD; default today).")
    ] = None,
) -> None:
    """Record the consent of a participant enrolled without it (audited).

    Example: studytool participant consent data/s1 P01 --date 2026-05-04
    """
    from studytool.study.lifecycle import record_consent
    from studytool.study.studydir import open_study

    with open_study(study_dir) as study:
        p = record_consent(study, pid, on=parse_date(on, "--date") or date.today())
    typer.echo(f"{p.pid}: consent recorded ({p.consent_on})")


@participant_app.command("withdraw")
def participant_withdraw(
    study_dir: DirArg,
    pid: PidArg,
    reason: Annotated[
        str | None, typer.Option("--reason", help="Why (required; audited, in the report).")
    ] = None,
    on: Annotated[
        str | None, typer.Option("--date", help="Day of withdrawal (YYYY-MM-DD; default today).")
    ] = None,
) -> None:
    """Withdraw a participant: no further sessions; every recording and answer is kept; the
    analysis excludes them by id with the reason (or keeps their completed sessions if the
    analysis plan says 'withdrawn: include_completed_sessions'). The allocation slot stays taken.

    Example: studytool participant withdraw data/s1 P03 --reason "moved away"
    """
    from studytool.study.lifecycle import withdraw
    from studytool.study.studydir import open_study

    with open_study(study_dir) as study:
        p = withdraw(study, pid, reason=reason, on=parse_date(on, "--date"))
    typer.echo(
        f"{p.pid} withdrew on {p.withdrawn_on}: no further sessions; their data are kept and "
        "the analysis plan decides what counts (the reason is in the report)"
    )


@participant_app.command("list")
def participant_list(
    study_dir: DirArg,
    unblind: Annotated[
        bool,
        typer.Option(
            "--unblind", help="Show groups and demographics (experimenter only; audited)."
        ),
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON for scripts.")] = False,
) -> None:
    """List enrolled participants: stratum, enrolment and consent day, active or withdrawn
    (groups and demographics only with --unblind, which the audit log records).

    Example: studytool participant list data/s1 --unblind --json
    """
    from studytool.study.studydir import list_participants, open_study

    with open_study(study_dir) as study:
        rows = list_participants(study, unblind=unblind)
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    table = Table(
        "participant", "robotics experience", "synthetic", "enrolled", "consent", "status"
    )
    if unblind:
        table.add_column("group")
        table.add_column("demographics")
    for r in rows:
        cells = [str(r["participant"]), str(r["robotics_experience"])]
        cells += ["yes" if r["synthetic"] else "no", str(r["enrolled_on"])]
        cells += [str(r["consent_on"] or "-"), str(r["status"])]
        if unblind:
            demo = r["demographics"]
            assert isinstance(demo, dict)
            cells += [str(r["group"]), ", ".join(f"{k} {v}" for k, v in demo.items())]
        table.add_row(*cells)
    Console().print(table)


def schedule_cmd(
    study_dir: DirArg,
    start: Annotated[
        str | None, typer.Option("--start", help="First possible day (YYYY-MM-DD; today).")
    ] = None,
    country: Annotated[
        str | None, typer.Option("--country", help="Public holidays of this country (e.g. DE).")
    ] = None,
    subdiv: Annotated[
        str | None, typer.Option("--subdiv", help="Subdivision for holidays (e.g. BY).")
    ] = None,
    ics: Annotated[Path | None, typer.Option("--ics", help="Write an iCalendar file.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON for scripts.")] = False,
) -> None:
    """Plan every participant's remaining sessions on workdays, the protocol's gap apart.

    Example: studytool schedule data/s1 --start 2026-05-04 --country DE --subdiv BY --ics s1.ics
    """
    from studytool.study.schedule import schedule_study, write_ics
    from studytool.study.studydir import open_study

    with open_study(study_dir) as study:
        plan = schedule_study(
            study,
            start=parse_date(start, "--start") or date.today(),
            country=country,
            subdiv=subdiv,
        )
        if ics is not None:
            write_ics(ics, plan, study_id=study.study_id)
    if as_json:
        rows = [
            {"participant": p.pid, "session": p.session, "date": p.day.isoformat(), "done": p.done}
            for p in plan
        ]
        typer.echo(json.dumps(rows, indent=2))
        return
    table = Table("participant", "session", "date", "done")
    for p in plan:
        table.add_row(p.pid, str(p.session), f"{p.day:%a %Y-%m-%d}", "yes" if p.done else "")
    Console().print(table)
    if ics is not None:
        typer.echo(f"wrote {ics}")


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.add_typer(participant_app, name="participant")
    app.command("schedule")(schedule_cmd)
