"""Session commands: session run/status/void/note, simulate, expert record. Thin wrappers
over :mod:`studytool.study` (docs/study.md)."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Annotated

import typer

from studytool.cli.common import DirArg, PidArg, parse_date
from studytool.errors import EnrollmentError

if TYPE_CHECKING:
    from studytool.backends.factory import BackendRequest

session_app = typer.Typer(
    help="Run sessions and see their status.\n\nExample: studytool session run data/s1 P01",
    no_args_is_help=True,
)
expert_app = typer.Typer(
    help="The expert demonstration (r_d of the sc heuristic).\n\nExample: studytool expert "
    "record data/s1",
    no_args_is_help=True,
)


RosHostOpt = Annotated[
    str | None, typer.Option("--ros-host", help="ros: rosbridge host (overrides the profile).")
]
RosPortOpt = Annotated[
    int | None, typer.Option("--ros-port", help="ros: rosbridge port (overrides the profile).")
]
BackendOptionOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--backend-option",
        help="KEY=VALUE for the backend (repeatable), e.g. connect_timeout_s=10.",
    ),
]


def _backend_request(
    backend: str,
    items: list[str] | None,
    *,
    live: bool,
    ros_host: str | None,
    ros_port: int | None,
) -> BackendRequest:
    """``--backend`` with its ``--backend-option KEY=VALUE`` items and the ros flags, validated
    (name, known keys, typed values, the flags only for ros) before anything runs."""
    from studytool.backends.factory import parse_backend_request

    options: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise EnrollmentError(f"--backend-option {item!r}: expected KEY=VALUE")
        if key.strip() in options:
            raise EnrollmentError(f"--backend-option {key.strip()!r} is given twice")
        options[key.strip()] = value.strip()
    return parse_backend_request(backend, options, ros_host=ros_host, ros_port=ros_port, live=live)


@session_app.command("run")
def session_run(
    study_dir: DirArg,
    pid: PidArg,
    session: Annotated[
        int | None, typer.Option("--session", help="Session number (default: the next).")
    ] = None,
    backend: Annotated[str, typer.Option("--backend", help="sim or ros.")] = "sim",
    editor: Annotated[
        str,
        typer.Option(
            "--editor",
            help="terminal, file:PATH, synthetic, vr (ros: VR chart) or web (browser chart).",
        ),
    ] = "terminal",
    survey: Annotated[
        str, typer.Option("--survey", help="terminal, file:PATH or synthetic.")
    ] = "terminal",
    override: Annotated[
        bool, typer.Option("--override", help="Run although too early or out of order.")
    ] = False,
    reason: Annotated[
        str | None, typer.Option("--reason", help="Why (required with --override; audited).")
    ] = None,
    today: Annotated[
        str | None, typer.Option("--date", help="Session date (YYYY-MM-DD; default today).")
    ] = None,
    free_operation: Annotated[
        bool | None,
        typer.Option(
            "--free-operation/--no-free-operation",
            help="Post-trial free operation (default: on, off for synthetic on sim).",
        ),
    ] = None,
    display: Annotated[
        bool, typer.Option("--display/--no-display", help="Live trial display in the terminal.")
    ] = True,
    live: Annotated[
        bool,
        typer.Option(
            "--live", help="ros: serve the running trial to Foxglove on 127.0.0.1 (foxglove-sdk)."
        ),
    ] = False,
    ros_host: RosHostOpt = None,
    ros_port: RosPortOpt = None,
    backend_option: BackendOptionOpt = None,
    chart_host: Annotated[
        str | None,
        typer.Option(
            "--chart-host",
            help="web: bind the chart here (default 127.0.0.1; elsewhere the URL has a token).",
        ),
    ] = None,
    chart_port: Annotated[
        int | None, typer.Option("--chart-port", help="web: the chart's port (default 8766).")
    ] = None,
    practice: Annotated[
        bool,
        typer.Option(
            "--practice",
            help="Practise the session's trials and editor: recorded to DIR/practice/, no "
            "registry row, nothing used up.",
        ),
    ] = False,
) -> None:
    """Run (or resume) a participant's next session: trials, the post-trial minute (the robot
    and, for an editing participant, the chart at once), surveys, then a summary.

    Example: studytool session run data/s1 P01 --editor terminal --survey terminal
    """
    from studytool.study import SessionOptions, parse_channel, run_session
    from studytool.study.channels import with_chart_address

    editor_spec = with_chart_address(
        parse_channel(editor, option="--editor"), chart_host, chart_port
    )
    survey_spec = parse_channel(survey, option="--survey")
    request = _backend_request(
        backend, backend_option, live=live, ros_host=ros_host, ros_port=ros_port
    )
    result = run_session(
        study_dir,
        pid,
        options=SessionOptions(
            session=session,
            backend=request,
            editor=editor_spec,
            survey=survey_spec,
            override=override,
            reason=reason,
            today=parse_date(today, "--date"),
            free_operation=free_operation,
            live=display,
            practice=practice,
        ),
    )
    if result.interrupted_recovered:
        typer.echo(f"recovered {result.interrupted_recovered} interrupted attempt(s)", err=True)


@session_app.command("status")
def session_status(
    study_dir: DirArg,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON for scripts.")] = False,
) -> None:
    """Who is due when, who is in a session now, whose session was interrupted, what is done
    and missing per session (80 columns; --json has every field).

    Example: studytool session status data/s1 --json
    """
    from studytool.study.status import status_lines, study_status
    from studytool.study.studydir import open_study

    with open_study(study_dir) as study:
        states = study_status(study)
        n_sessions = study.protocol.sessions
    if as_json:
        typer.echo(json.dumps([s.as_dict() for s in states], indent=2))
        return
    typer.echo("\n".join(status_lines(states, n_sessions)))


@session_app.command("void")
def session_void(
    study_dir: DirArg,
    pid: PidArg,
    session: Annotated[int, typer.Option("--session", help="The session to void.")],
    reason: Annotated[
        str | None, typer.Option("--reason", help="Why (required; audited, in the report).")
    ] = None,
) -> None:
    """Void a session: its recordings stay on disk and its rows in the registry, but it leaves
    the analysis, and the session can run again (into a new folder). Allocation is untouched.

    Example: studytool session void data/s1 P02 --session 1 --reason "wrong testbed mounted"
    """
    from studytool.study.lifecycle import void_session

    r = void_session(study_dir, pid, session, reason=reason)
    typer.echo(
        f"{pid} session {session} voided ({r.attempts} attempt(s) kept, out of the analysis); "
        f"it can run again: its next run records to {r.next_dir}"
    )


@session_app.command("note")
def session_note(
    study_dir: DirArg,
    pid: PidArg,
    text: Annotated[str, typer.Argument(help="The note (no names: pseudonyms only).")],
    session: Annotated[int, typer.Option("--session", help="The session it is about.")],
) -> None:
    """Add an experimenter's note to a session (audited; listed in the report's appendix).

    Example: studytool session note data/s1 P01 --session 2 "VR headset refitted after trial 3"
    """
    from studytool.study.lifecycle import add_note
    from studytool.study.studydir import open_study

    with open_study(study_dir) as study:
        n = add_note(study, pid, session, text)
    typer.echo(f"note {n.id} on {pid} session {session} recorded")


def simulate_cmd(
    study_dir: DirArg,
    seed: Annotated[
        int | None, typer.Option("--seed", help="Simulation seed (default: the study's).")
    ] = None,
    workers: Annotated[int, typer.Option("--workers", help="Parallel processes.")] = 2,
    start: Annotated[
        str | None, typer.Option("--start", help="Virtual first day (YYYY-MM-DD).")
    ] = None,
    free_operation: Annotated[
        bool, typer.Option("--free-operation", help="Also simulate the free-operation windows.")
    ] = False,
) -> None:
    """Enroll synthetic participants and run every remaining session (resumable).

    Example: studytool simulate data/sim1 --seed 3 --workers 2
    """
    from studytool.study.simulate import simulate_study

    r = simulate_study(
        study_dir,
        seed=seed,
        workers=workers,
        start=parse_date(start, "--start"),
        free_operation=free_operation,
    )
    typer.echo(
        f"simulated study {study_dir}: {r.participants} participants ({r.enrolled_now} enrolled "
        f"now), {r.sessions_run} sessions run, {r.trials_complete}/{r.trials_total} trials"
    )


@expert_app.command("record")
def expert_record(
    study_dir: DirArg,
    backend: Annotated[
        str, typer.Option("--backend", help="sim (synthetic expert) or ros (a real expert).")
    ] = "sim",
    backend_option: BackendOptionOpt = None,
    ros_host: RosHostOpt = None,
    ros_port: RosPortOpt = None,
) -> None:
    """Record the expert demonstration that gives r_d for the sc heuristic (eqs. 15-16).

    Example: studytool expert record data/s1 --backend ros --ros-host 192.0.2.10
    """
    from studytool.study.expert import record_expert

    request = _backend_request(
        backend, backend_option, live=False, ros_host=ros_host, ros_port=ros_port
    )
    r = record_expert(study_dir, backend=request)
    typer.echo(
        f"expert: {r.outcome} in {r.time_s:.1f} s ({r.path}); stored r_d (speed, depth, turn) "
        "= " + ", ".join(f"{v:.4g}" for v in r.r_d)
    )
    if r.held:
        typer.echo(
            f"the sc heuristic will hold {', '.join(r.held)}: r_d <= 0 there (eq. 15 divides by "
            "it), so that factor keeps its initial value for every sc participant"
        )
    else:
        typer.echo("the sc heuristic adapts speed, depth and turn (every r_d > 0)")
    if r.outcome != "success":
        typer.echo(f"warning: the demonstration ended as {r.outcome}, not success", err=True)


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.add_typer(session_app, name="session")
    app.command("simulate")(simulate_cmd)
    app.add_typer(expert_app, name="expert")
