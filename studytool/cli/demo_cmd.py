"""``studytool demo``: the paper's whole study, simulated end to end, then its report.

Creates a study from ``protocols/buzzwire.yaml`` (12 participants, 3 groups, 4 sessions of 5
trials), simulates every participant with the synthetic operator, editor and survey policies,
analyses the recordings with the paper's plan and writes the HTML and PDF report, whose method
notes carry the fidelity check (the paper's Table III beside this study's,
``studytool.study.fidelity``). Re-running the same command resumes an interrupted demo and
re-analyses a finished one.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from studytool.errors import EnrollmentError


def register(app: typer.Typer) -> None:
    """Add ``demo`` to ``app``."""
    app.command("demo")(demo_command)


def demo_command(
    out: Annotated[
        Path, typer.Option("--out", help="Where the report goes (report.html, report.pdf).")
    ] = Path("reports/demo"),
    study: Annotated[
        Path,
        typer.Option("--study", help="Study directory to create (or resume) for the demo."),
    ] = Path("data/demo"),
    seed: Annotated[int, typer.Option("--seed", help="Seed of allocation and simulation.")] = 7,
    workers: Annotated[int, typer.Option("--workers", help="Parallel processes.")] = 2,
    protocol: Annotated[
        Path | None,
        typer.Option("--protocol", help="Protocol file (default: the paper's buzzwire.yaml)."),
    ] = None,
) -> None:
    """Simulate the paper's whole study, analyse it and write the report (simulated data).

    Example: studytool demo --out reports/demo --seed 7
    """
    from studytool.report import analyze
    from studytool.resources import template_path
    from studytool.study.fidelity import fidelity_paragraphs, study_fidelity
    from studytool.study.simulate import simulate_study
    from studytool.study.studydir import init_study, open_study

    started = time.perf_counter()
    protocol_path = protocol or template_path("protocol", "buzzwire")
    if (study / "study.sqlite").exists():
        with open_study(study) as existing:
            if not existing.simulated and existing.registry.participants():
                raise EnrollmentError(
                    f"{study} holds a real (non-simulated) study; the demo never touches it: "
                    "choose another --study directory"
                )
            if existing.seed != seed:
                raise EnrollmentError(
                    f"{study} is a demo made with --seed {existing.seed}, not {seed}: "
                    "use that seed to resume it, or choose another --study directory"
                )
        typer.echo(f"resuming the simulated study in {study}", err=True)
    else:
        init_study(study, protocol_path=protocol_path, seed=seed).close()
        source = protocol_path if protocol else "the template protocol/buzzwire"
        typer.echo(f"created simulated study {study} from {source}", err=True)
    with open_study(study) as opened:
        p = opened.protocol
        trials = p.n_participants * p.sessions * p.trials_per_session
    typer.echo(
        f"writing the study to {study.resolve()}: {p.n_participants} participants x"
        f" {p.sessions} sessions x {p.trials_per_session} trials = {trials} trial recordings",
        err=True,
    )
    sim = simulate_study(study, seed=seed, workers=workers)
    typer.echo(
        f"simulated {sim.participants} participants: "
        f"{sim.trials_complete}/{sim.trials_total} trials complete",
        err=True,
    )
    size = sum(f.stat().st_size for f in study.rglob("*") if f.is_file())
    typer.echo(f"the study takes {size / 1e6:.1f} MB on disk ({study.resolve()})", err=True)
    notes = fidelity_paragraphs(study_fidelity(study), label=f"this simulated study (seed {seed})")
    result = analyze(study, out, method_notes=notes)
    elapsed = time.perf_counter() - started
    typer.echo(f"demo finished in {elapsed:.0f} s (SIMULATED data)")
    typer.echo(f"report: {result.outputs['html']}")
    typer.echo(f"        {result.outputs['pdf']}")
