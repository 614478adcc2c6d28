"""The ``studytool`` command line: thin typer commands over the library.

Every :class:`~studytool.errors.StudytoolError` becomes one line on stderr and exit code 2;
Ctrl-C becomes one line and exit code 130. Command groups live in sibling modules, each with
a ``register(app)`` function.
"""

from __future__ import annotations

from typing import Annotated, Any

import typer
from typer.core import TyperGroup

from studytool import __version__
from studytool.errors import StudytoolError


class _ErrorMappingGroup(TyperGroup):
    """Maps library errors to a one-line message and exit code 2 (sqlite-utils style)."""

    def invoke(self, ctx: Any) -> Any:  # typer vendors click; its Context is private
        try:
            return super().invoke(ctx)
        except StudytoolError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            typer.echo("interrupted (Ctrl-C); run the same command again to resume", err=True)
            raise typer.Exit(130) from None


app = typer.Typer(
    cls=_ErrorMappingGroup,
    name="studytool",
    help=(
        "Run and analyse user studies of user-customizable shared-control teleoperation "
        "(the buzz-wire study of Luo et al.).\n\nExample: studytool demo --out reports/demo"
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    rich_markup_mode=None,
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"studytool {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version_callback, is_eager=True, help="Print the version."
        ),
    ] = False,
) -> None:
    """Run and analyse shared-control teleoperation user studies."""


def _register_all() -> None:
    from studytool.cli import (
        analyze_cmd,
        demo_cmd,
        export_cmd,
        participant_cmds,
        power_cmd,
        record_cmds,
        session_cmds,
        study_cmds,
        template_cmds,
    )

    for module in (
        demo_cmd,
        study_cmds,
        participant_cmds,
        session_cmds,
        record_cmds,
        analyze_cmd,
        export_cmd,
        power_cmd,
        template_cmds,
    ):
        module.register(app)


_register_all()


def main() -> None:
    """Console-script entry point."""
    app()
