"""What the study, participant and session commands share: the directory and participant
arguments, and dates given on the command line."""

from __future__ import annotations

from datetime import date
from pathlib import Path
from typing import Annotated

import typer

from studytool.errors import EnrollmentError


def parse_date(value: str | None, option: str) -> date | None:
    if value is None:
        return None
    try:
        return date.fromisoformat(value)
    except ValueError:
        raise EnrollmentError(f"{option} {value!r} is not a date (YYYY-MM-DD)") from None


DirArg = Annotated[Path, typer.Argument(help="The study directory.", show_default=False)]
PidArg = Annotated[str, typer.Argument(help="Pseudonymous participant id (never a name).")]
