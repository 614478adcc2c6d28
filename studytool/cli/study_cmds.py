"""Study directory commands: study init, files, set-lab-profile. Thin wrappers over
:mod:`studytool.study` (docs/study.md)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from studytool.cli.common import DirArg
from studytool.errors import EnrollmentError

study_app = typer.Typer(
    help="Create study directories.\n\nExample: studytool study init data/s1 "
    "--protocol protocols/buzzwire.yaml",
    no_args_is_help=True,
)


def _template_or_path(value: str, kind: str, option: str) -> Path:
    """A file path (with a folder or a ``.yaml``/``.yml`` suffix: ``./mine.yaml``,
    ``mystudy/buzzwire.yaml``), or else the name of a shipped template of ``kind``
    (``buzzwire``). A bare name is never looked up in the working folder: a file or folder
    there called like a template is not taken for it (issue 16)."""
    from studytool.resources import template_path, templates

    path = Path(value)
    if path.suffix in (".yaml", ".yml") or "/" in value or "\\" in value:
        return path
    candidate = template_path(kind, value)
    if candidate.is_file():
        return candidate
    names = ", ".join(t.name for t in templates() if t.kind == kind)
    raise EnrollmentError(
        f"{option} {value!r}: no {kind} template of that name ({names}); give a file by its "
        f"path (e.g. ./{value}.yaml)"
    )


@study_app.command("init")
def study_init(
    study_dir: DirArg,
    protocol: Annotated[
        str,
        typer.Option(
            "--protocol",
            help="Protocol file, or the name of a shipped protocol template (buzzwire).",
        ),
    ],
    seed: Annotated[int, typer.Option("--seed", help="Seed of the allocation sequence.")] = 0,
    lab_profile: Annotated[
        str | None,
        typer.Option(
            "--lab-profile",
            help="Lab profile file or template name (default: the kortex-vr template).",
        ),
    ] = None,
    plan: Annotated[
        str | None,
        typer.Option(
            "--plan", help="Analysis plan file or template name (default: buzzwire-paper)."
        ),
    ] = None,
) -> None:
    """Create a study directory: the frozen configuration (protocol, controller, testbeds,
    questionnaires, analysis plan) and the lab profile, each sha256 in the registry, and the
    allocation sequence. Every later command reads these copies, never the templates.

    Example: studytool study init data/s1 --protocol buzzwire --seed 7
    """
    from studytool.study.studydir import init_study

    with init_study(
        study_dir,
        protocol_path=_template_or_path(protocol, "protocol", "--protocol"),
        seed=seed,
        lab_profile=None
        if lab_profile is None
        else _template_or_path(lab_profile, "lab-profile", "--lab-profile"),
        plan=None if plan is None else _template_or_path(plan, "plan", "--plan"),
    ) as study:
        files = study.registry.files()
        typer.echo(
            f"created {study_dir} (protocol {study.protocol.name}, controller "
            f"{study.protocol.controller}, {study.protocol.n_participants} participants; "
            f"{len(files)} files frozen, see 'studytool study files {study_dir}')"
        )


@study_app.command("files")
def study_files(
    study_dir: DirArg,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON for scripts.")] = False,
) -> None:
    """List the study's configuration files, their sha256 and whether they are frozen.

    Example: studytool study files data/s1
    """
    from studytool.study.studydir import open_study

    with open_study(study_dir) as study:
        files = list(study.registry.files().values())
    if as_json:
        rows = [
            {"file": f.name, "role": f.role, "sha256": f.sha256, "frozen": f.frozen} for f in files
        ]
        typer.echo(json.dumps(rows, indent=2))
        return
    table = Table("file", "role", "sha256", "frozen")
    for f in files:
        table.add_row(f.name, f.role, f.sha256[:16] + "...", "yes" if f.frozen else "no")
    Console().print(table)


@study_app.command("set-lab-profile")
def study_set_lab_profile(
    study_dir: DirArg,
    profile: Annotated[
        str, typer.Argument(help="The new lab profile file (or a lab-profile template name).")
    ],
    reason: Annotated[
        str | None, typer.Option("--reason", help="Why it changes (audited).")
    ] = None,
) -> None:
    """Replace the study's lab profile (robot address, topics, safety limits); the change and
    its sha256 go to the audit log and every later recording names the new hash. Editing
    DIR/lab-profile.yaml in place works too: the next command records it.

    Example: studytool study set-lab-profile data/s1 mylab.yaml --reason "new robot IP"
    """
    from studytool.study.config import set_lab_profile
    from studytool.study.studydir import open_study

    source = _template_or_path(profile, "lab-profile", "PROFILE")
    with open_study(study_dir) as study:
        sha = set_lab_profile(study.dir, study.registry, source, reason=reason)
    typer.echo(f"lab profile of {study_dir} is now {source} (sha256 {sha[:12]}...)")


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.add_typer(study_app, name="study")
