"""The participant channels: how the factor editor and the surveys reach the person.

A channel is chosen per session with ``--editor`` and ``--survey``, parsed once at the boundary
by :func:`parse_channel` into a :data:`ChannelSpec`:

* :class:`Terminal`: the experimenter's terminal (:class:`ConsoleIO`, answers typed);
* :class:`ScriptFile`: scripted answers, the lines of a file exactly as they would be typed
  (:class:`ScriptIO`; one file may serve as editor and survey: one cursor);
* :class:`Synthetic`: the simulator's editing and survey policies, seeded from the structured
  :class:`~studytool.core.where.Where` of each edit or survey (never from message text);
* :class:`VrChart` (``--editor`` only, ``--backend ros``): the VR spider chart over rosbridge;
* :class:`BrowserChart` (``--editor`` only, any backend): the spider chart as a web page
  (:mod:`studytool.study.webchart`, the ``web`` extra), on ``--chart-host``/``--chart-port``.

:class:`ParticipantChannels` builds a session's editor, survey and read-only viewer from the
two specs and checks them before the session writes anything. A new channel is a new spec
here plus its case in :class:`ParticipantChannels`.

Concealment: no channel names or hints at the group or the control mode.
"""

from __future__ import annotations

import ipaddress
import re
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeAlias

import numpy as np
from rich.console import Console

from studytool.backends.base import FactorChart
from studytool.core.survey import SurveyItem
from studytool.core.where import Where
from studytool.errors import SessionError
from studytool.study.console import EnterStops
from studytool.study.interact import (
    FactorEditor,
    InteractiveFactorEditor,
    InteractiveSurvey,
    ParticipantIO,
    SurveyResponder,
)
from studytool.study.seeds import derive_seed
from studytool.study.webchart.channel import (
    DEFAULT_CHART_HOST,
    DEFAULT_CHART_PORT,
    WebChart,
    WebFactorEditor,
)
from studytool.study.window import (
    MirroredWindow,
    PostTrialWindow,
    ScriptedWindow,
    SyntheticWindow,
    TerminalWindow,
    VrWindow,
    WebWindow,
)
from studytool.types import ControlMode, Factors, TrialSummary

if TYPE_CHECKING:
    from studytool.sim.operator import OperatorProfile


# -- the specs ----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Terminal:
    """The experimenter's terminal (``terminal``)."""

    def __str__(self) -> str:
        return "terminal"


@dataclass(frozen=True, slots=True)
class ScriptFile:
    """Scripted answers from a file (``file:PATH``)."""

    path: Path

    def __str__(self) -> str:
        return f"file:{self.path}"


@dataclass(frozen=True, slots=True)
class Synthetic:
    """The simulator's policies (``synthetic``)."""

    def __str__(self) -> str:
        return "synthetic"


@dataclass(frozen=True, slots=True)
class VrChart:
    """The VR spider chart over rosbridge (``vr``; editor only, ``--backend ros``)."""

    def __str__(self) -> str:
        return "vr"


# -- issue 16: the browser chart (begin) ---------------------------------------------------------
@dataclass(frozen=True, slots=True)
class BrowserChart:
    """The spider chart in a browser (``web``; editor only), served on ``host:port``
    (127.0.0.1:8766 unless ``--chart-host``/``--chart-port``; port 0: any free port)."""

    host: str = DEFAULT_CHART_HOST
    port: int = DEFAULT_CHART_PORT

    def __str__(self) -> str:
        return "web"


_HOST_RE = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9.\-]*[A-Za-z0-9])?$")


def with_chart_address(spec: ChannelSpec, host: str | None, port: int | None) -> ChannelSpec:
    """``spec`` with the ``--chart-host``/``--chart-port`` flags applied (``--editor web``
    only); a one-line :class:`SessionError` for a flag without it or a bad value."""
    if host is None and port is None:
        return spec
    if not isinstance(spec, BrowserChart):
        raise SessionError("--chart-host/--chart-port: for --editor web only")
    if host is not None:
        h = host.strip()
        try:
            ipaddress.ip_address(h)
        except ValueError:
            if not _HOST_RE.match(h):
                raise SessionError(
                    f"--chart-host {host!r}: give a host name or an IP address of this machine"
                ) from None
        spec = replace(spec, host=h)
    if port is not None:
        if not 0 <= port <= 65535:
            raise SessionError(f"--chart-port {port}: must be a port number 0-65535 (0: any)")
        spec = replace(spec, port=port)
    return spec


# -- issue 16: the browser chart (end) -----------------------------------------------------------

ChannelSpec: TypeAlias = Terminal | ScriptFile | Synthetic | VrChart | BrowserChart

_FORMS = {
    True: "terminal, file:PATH, synthetic, vr or web",
    False: "terminal, file:PATH or synthetic",
}


def parse_channel(text: str, *, option: str = "--editor") -> ChannelSpec:
    """``terminal``, ``file:PATH``, ``synthetic`` or (not for ``--survey``) ``vr`` or ``web``
    -> its spec; a one-line :class:`SessionError` naming ``option`` and the valid forms
    otherwise."""
    vr_ok = option != "--survey"
    t = text.strip()
    if t == "terminal":
        return Terminal()
    if t == "synthetic":
        return Synthetic()
    if t == "vr" and vr_ok:
        return VrChart()
    if t == "web" and vr_ok:
        return BrowserChart()
    if t.startswith("file:") and t[5:].strip():
        return ScriptFile(Path(t[5:].strip()))
    raise SessionError(f"{option} {text!r} is not a channel; use {_FORMS[vr_ok]}")


# -- line-based channels: the terminal and scripted files ---------------------------------------


class ConsoleIO:
    """The terminal: rich console output, answers from ``input_fn`` (default: ``input``)."""

    def __init__(self, console: Console, input_fn: Callable[[str], str] | None = None) -> None:
        self.console = console
        self._input = input_fn or input

    def say(self, text: str) -> None:
        self.console.print(text, markup=False, highlight=False)

    def ask(self, prompt: str) -> str:
        self.console.print(prompt, end="", markup=False, highlight=False)
        try:
            return self._input("")
        except EOFError:
            raise SessionError("input ended (EOF) while waiting for an answer") from None


class ScriptIO:
    """A scripted participant: answers are the lines of ``path`` in order (``#`` comments and
    blank lines skipped); output goes to ``console`` as at the terminal. One instance is used
    for a whole run, so the file holds every answer of the run in the order they are asked."""

    def __init__(self, path: Path, console: Console) -> None:
        self.path = path
        self.console = console
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except OSError as exc:
            raise SessionError(f"{path}: cannot read the answer file ({exc.strerror})") from None
        except UnicodeDecodeError as exc:
            raise SessionError(f"{path}: the answer file is not UTF-8 (byte {exc.start})") from None
        self._lines: Iterator[tuple[int, str]] = iter(
            (i + 1, ln.strip())
            for i, ln in enumerate(lines)
            if ln.strip() and not ln.strip().startswith("#")
        )
        self.line = 0

    def say(self, text: str) -> None:
        self.console.print(text, markup=False, highlight=False)

    def ask(self, prompt: str) -> str:
        self.console.print(prompt, end="", markup=False, highlight=False)
        try:
            self.line, answer = next(self._lines)
        except StopIteration:
            raise SessionError(
                f"{self.path}: ran out of answers (after line {self.line}) at prompt "
                f"{prompt.strip()!r}"
            ) from None
        self.console.print(answer, markup=False, highlight=False)
        return answer

    def next_line(self, prompt: str) -> str:
        """The next answer without echoing it (a live window echoes each line when it applies
        it); the same cursor as :meth:`ask`."""
        try:
            self.line, answer = next(self._lines)
        except StopIteration:
            raise SessionError(
                f"{self.path}: ran out of answers (after line {self.line}) at prompt "
                f"{prompt.strip()!r}"
            ) from None
        return answer


# -- the synthetic participant ------------------------------------------------------------------


def edit_seed(study_seed: int, where: Where) -> int:
    """The seed of a synthetic edit after the trial ``where`` (from its fields only)."""
    return derive_seed(study_seed, "edit", where.pid, where.session, where.trial)


def survey_seed(study_seed: int, where: Where) -> int:
    """The seed of a synthetic questionnaire ``where`` (from its fields only)."""
    return derive_seed(study_seed, "survey", where.pid, where.session, where.survey)


class SyntheticEditor:
    """The simulator's factor-editing policy, seeded per trial (so resume is exact)."""

    def __init__(self, profile: OperatorProfile, study_seed: int) -> None:
        from studytool.sim.policies import FactorEditingPolicy

        self.policy = FactorEditingPolicy(profile)
        self.study_seed = study_seed

    def edit(self, factors: Factors, *, summary: TrialSummary, where: Where) -> Factors:
        rng = np.random.default_rng(edit_seed(self.study_seed, where))
        return self.policy.edit(factors, summary, rng)


class SyntheticSurvey:
    """The simulator's survey-answering policy; answers are validated like typed ones.

    ``rated_trials(where)``: the trials the questionnaire ``where`` is about.
    """

    def __init__(
        self,
        profile: OperatorProfile,
        study_seed: int,
        rated_trials: Callable[[Where], list[TrialSummary]],
    ) -> None:
        from studytool.sim.policies import SurveyPolicy

        self.policy = SurveyPolicy(profile)
        self.study_seed = study_seed
        self.rated_trials = rated_trials

    def answer(self, items: Sequence[SurveyItem], *, where: Where) -> dict[str, int]:
        rng = np.random.default_rng(survey_seed(self.study_seed, where))
        raw = self.policy.answer(list(items), self.rated_trials(where), rng)
        out: dict[str, int] = {}
        for item in items:
            v = raw.get(item.id)
            if v is None or not item.valid(int(v)):
                raise SessionError(f"{where}: synthetic answer {v!r} to {item.id!r} is invalid")
            out[item.id] = int(v)
        return out


# -- the VR chart --------------------------------------------------------------------------------


class ChartBackend(Protocol):
    """What the VR editor needs of a backend: the post-trial chart window."""

    def open_edit_window(self, factors: Factors, *, mode: Any, trial: str = "") -> None: ...

    def close_edit_window(self) -> Factors: ...

    @property
    def edit_confirmed(self) -> bool: ...

    def close(self) -> None: ...


class VrFactorEditor:
    """``--editor vr``: the participant edits on the VR spider chart (``ros`` backend only).

    The post-trial window opens on the lab's rosbridge for the protocol's free-operation time
    (the participant's confirm on the chart, or Enter at the experimenter's terminal, ends it
    early; Ctrl-C still interrupts); the backend
    accepts chart edits only while it is open and validates them like terminal edits (steps of
    0.05 in [0.1, 1]; others are ignored and logged). The confirmed factors are those the
    chart holds when the window closes.
    """

    def __init__(
        self,
        make_backend: Callable[[], Any],
        *,
        window_s: float,
        ends_early: Callable[[], bool] | None = None,
    ) -> None:
        self.make_backend = make_backend
        self.window_s = window_s
        self.ends_early = ends_early  # e.g. the experimenter pressed Enter

    def edit(self, factors: Factors, *, summary: TrialSummary, where: Where) -> Factors:
        backend: ChartBackend = self.make_backend()
        try:
            backend.open_edit_window(factors, mode="sc_user", trial=str(where))
            ends_early = self.ends_early
            enter = EnterStops() if ends_early is None and sys.stdin.isatty() else None
            if enter is not None:
                ends_early = lambda: enter.pressed  # noqa: E731
            end = time.monotonic() + self.window_s
            try:
                while time.monotonic() < end and not (ends_early and ends_early()):
                    if backend.edit_confirmed:  # issue 16: the chart's confirm
                        break
                    time.sleep(0.05)
            finally:
                if enter is not None:
                    enter.stop()
            return backend.close_edit_window()
        finally:
            backend.close()


# -- a session's channels ------------------------------------------------------------------------


class ParticipantChannels:
    """The editor, the survey and the read-only viewer of one session, from two specs.

    ``backend``: the session's backend name (``--editor vr`` needs ``ros``). ``profile``: the
    synthetic operator profile (called only for :class:`Synthetic` channels). ``rated_trials``:
    the trials a questionnaire is about (synthetic survey). ``chart_backend``: opens the
    backend that shows the VR chart, ``window_s`` its post-trial window.
    """

    def __init__(
        self,
        editor: ChannelSpec,
        survey: ChannelSpec,
        console: Console,
        *,
        backend: str,
        study_seed: int,
        profile: Callable[[], OperatorProfile],
        rated_trials: Callable[[Where], list[TrialSummary]],
        chart_backend: Callable[[], Any],
        window_s: float,
    ) -> None:
        self.editor_spec = editor
        self.survey_spec = survey
        self.console = console
        self.backend = backend
        self.study_seed = study_seed
        self._profile = profile
        self._rated_trials = rated_trials
        self._chart_backend = chart_backend
        self._window_s = window_s
        self._ios: dict[ChannelSpec, ParticipantIO] = {}
        self._web: WebChart | None = None
        self._scripts: dict[ScriptFile, ScriptIO] = {}

    def validate(self) -> None:
        """Refuse a bad channel now (an unreadable answer file, ``vr`` without the ros backend
        or as a survey), before the session writes anything. The same check for every group,
        so it reveals nothing."""
        if isinstance(self.editor_spec, VrChart) and self.backend != "ros":
            raise SessionError("--editor vr needs --backend ros (the VR spider chart)")
        if isinstance(self.survey_spec, (VrChart, BrowserChart)):
            raise SessionError(
                f"--survey {self.survey_spec} is not a survey channel; use {_FORMS[False]}"
            )
        for spec in (self.editor_spec, self.survey_spec):
            if isinstance(spec, (Terminal, ScriptFile)):
                self._io(spec)

    @property
    def vr_editor(self) -> bool:
        """True when the post-trial edit is the VR chart window (it replaces free operation)."""
        return isinstance(self.editor_spec, VrChart)

    # -- issue 16: the browser chart (begin) -----------------------------------------------------
    @property
    def window_editor(self) -> bool:
        """True when the post-trial edit is a chart window, VR or browser (it replaces free
        operation)."""
        return isinstance(self.editor_spec, (VrChart, BrowserChart))

    def start_chart(self) -> str | None:
        """``--editor web``: serve the chart (before anything is written; a bind failure is a
        :class:`SessionError`) and return its URL, the same for every group; else None."""
        spec = self.editor_spec
        if not isinstance(spec, BrowserChart):
            return None
        if self._web is None:
            self._web = WebChart(host=spec.host, port=spec.port)
            try:
                self._web.start()
            except BaseException:
                self._web = None
                raise
        return self._web.url

    @property
    def web_chart(self) -> WebChart | None:
        """The browser chart once :meth:`start_chart` served it (its window: ``.window``)."""
        return self._web

    def show_chart(self, factors: Factors, *, mode: ControlMode, trial: str) -> None:
        """Show ``factors`` read-only on the browser chart (the ``sc`` group's updated
        settings) until the next trial; nothing without one."""
        if self._web is not None:
            self._web.open_window(factors, mode=mode, trial=trial)

    def hide_chart(self, factors: Factors, *, mode: ControlMode, trial: str) -> None:
        """A trial starts with ``factors``: the browser chart is hidden."""
        if self._web is not None:
            self._web.show_trial(factors, mode=mode, trial=trial)

    def close(self) -> None:
        """Stop the browser chart (idempotent)."""
        web, self._web = self._web, None
        if web is not None:
            web.close()

    # -- issue 16: the browser chart (end) -------------------------------------------------------

    @property
    def synthetic_editor(self) -> bool:
        return isinstance(self.editor_spec, Synthetic)

    @property
    def enter_ends_free_operation(self) -> bool:
        """Enter at a real terminal ends a free-operation window early."""
        return isinstance(self.editor_spec, Terminal) and sys.stdin.isatty()

    def editor(self) -> FactorEditor:
        spec = self.editor_spec
        if isinstance(spec, Synthetic):
            return SyntheticEditor(self._profile(), self.study_seed)
        if isinstance(spec, VrChart):
            return VrFactorEditor(self._chart_backend, window_s=self._window_s)
        if isinstance(spec, BrowserChart):
            if self._web is None:
                raise SessionError("--editor web: the chart is not served (start_chart first)")
            return WebFactorEditor(self._web, window_s=self._window_s)
        return InteractiveFactorEditor(self._io(spec))

    def window(self, *, summary: TrialSummary, chart: FactorChart | None) -> PostTrialWindow:
        """The chart of the post-trial minute (:mod:`studytool.study.window`) for this
        session's editor channel. ``chart``: the backend's chart, if it has one (the VR chart):
        ``--editor vr`` edits on it; any other editor is mirrored onto it (not editable)."""
        spec = self.editor_spec
        window: PostTrialWindow
        if isinstance(spec, VrChart):
            if chart is None:
                raise SessionError("--editor vr needs --backend ros (the VR spider chart)")
            return VrWindow(chart, echo=self.viewer())
        if isinstance(spec, BrowserChart):
            if self._web is None:
                raise SessionError("--editor web: the chart is not served (start_chart first)")
            window = WebWindow(self._web)
        elif isinstance(spec, Synthetic):
            editor = SyntheticEditor(self._profile(), self.study_seed)
            window = SyntheticWindow(
                lambda factors, where: editor.edit(factors, summary=summary, where=where)
            )
        elif isinstance(spec, ScriptFile):
            window = ScriptedWindow(self._script_io(spec))
        else:
            window = TerminalWindow(self._io(spec))
        return window if chart is None else MirroredWindow(window, chart)

    @property
    def live_terminal(self) -> bool:
        """True when a person types into the post-trial window at this terminal (it then runs
        in real time, without the live display, and owns the keyboard: no Enter-stops)."""
        return isinstance(self.editor_spec, Terminal)

    def survey(self) -> SurveyResponder:
        spec = self.survey_spec
        if isinstance(spec, Synthetic):
            return SyntheticSurvey(self._profile(), self.study_seed, self._rated_trials)
        if isinstance(spec, (VrChart, BrowserChart)):
            raise SessionError(f"--survey {spec} is not a survey channel; use {_FORMS[False]}")
        return InteractiveSurvey(self._io(spec))

    def viewer(self) -> ParticipantIO:
        """Where read-only screens go (the updated chart of the ``sc`` group)."""
        spec = self.editor_spec
        if isinstance(spec, (Terminal, ScriptFile)):
            return self._io(spec)
        return self._io(Terminal())

    def _io(self, spec: Terminal | ScriptFile) -> ParticipantIO:
        if isinstance(spec, ScriptFile):
            return self._script_io(spec)
        io = self._ios.get(spec)
        if io is None:
            io = ConsoleIO(self.console)
            self._ios[spec] = io
        return io

    def _script_io(self, spec: ScriptFile) -> ScriptIO:
        """One cursor per answer file for the whole run (editor and survey may share it)."""
        io = self._scripts.get(spec)
        if io is None:
            io = ScriptIO(spec.path, self.console)
            self._scripts[spec] = io
        return io
