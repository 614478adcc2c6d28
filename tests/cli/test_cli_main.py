"""The CLI as a whole: version, help with an example on every command, one-line errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.main import get_command
from typer.testing import CliRunner

from studytool import __version__
from studytool.cli.main import app

runner = CliRunner()


def _leaf_commands() -> list[list[str]]:
    """Every command path of the CLI, walked from the click tree (so new ones are included)."""
    root = get_command(app)
    out: list[list[str]] = []

    def walk(cmd: object, path: list[str]) -> None:
        subs = getattr(cmd, "commands", None)
        if subs:
            for name, sub in subs.items():
                walk(sub, [*path, name])
        else:
            out.append(path)

    walk(root, [])
    return out


def test_version_prints_the_package_version() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"studytool {__version__}"


def test_the_cli_has_the_commands_of_the_design() -> None:
    names = {" ".join(p) for p in _leaf_commands()}
    expected = {
        "demo", "study init", "participant add", "participant list", "schedule", "session run",
        "session status", "simulate", "recover", "import-bag", "analyze", "expert record",
    }  # fmt: skip
    assert expected <= names


@pytest.mark.parametrize("path", _leaf_commands(), ids=lambda p: " ".join(p))
def test_every_command_has_help_with_an_example(path: list[str]) -> None:
    result = runner.invoke(app, [*path, "--help"])
    assert result.exit_code == 0
    assert "Example: studytool " + path[0] in result.output


def test_a_library_error_is_one_line_on_stderr_with_exit_code_2(tmp_path: Path) -> None:
    # A real subprocess, so what the researcher sees (no traceback) is what is tested.
    proc = subprocess.run(
        [sys.executable, "-m", "studytool", "session", "status", str(tmp_path / "nowhere")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert "nowhere" in lines[0]
    assert "Traceback" not in proc.stderr


def test_ros_flags_are_refused_for_the_simulator_backend(tmp_path: Path) -> None:
    from studytool.backends.factory import RosOptions
    from studytool.cli.session_cmds import _backend_request
    from studytool.errors import BackendError, EnrollmentError

    with pytest.raises(BackendError, match="--ros-host, --ros-port: for --backend ros only"):
        _backend_request("sim", None, live=False, ros_host="h", ros_port=9090)
    with pytest.raises(EnrollmentError, match="'connect_timeout_s' is given twice"):
        _backend_request("ros", ["connect_timeout_s=2", "connect_timeout_s=3"], live=False,
                         ros_host=None, ros_port=None)  # fmt: skip
    req = _backend_request("ros", ["connect_timeout_s=2"], live=False, ros_host="h", ros_port=9090)
    assert req.name == "ros" and isinstance(req.options, RosOptions)
    assert (req.options.host, req.options.port, req.options.connect_timeout_s) == ("h", 9090, 2.0)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--participant", "../../elsewhere"], "not a pseudonymous id"),
        (["--participant", "P01", "--session", "0"], "start at 1"),
    ],
)
def test_import_bag_refuses_a_participant_id_or_number_that_is_not_a_trial_path(
    tmp_path: Path, args: list[str], message: str
) -> None:
    argv = ["import-bag", str(tmp_path / "x.bag"), "--study", str(tmp_path)]
    argv += ["--session", "1", "--trial", "1", *args]
    result = runner.invoke(app, argv)
    assert result.exit_code == 2
    assert message in result.output
    assert not (tmp_path / "recordings").exists()  # nothing written
