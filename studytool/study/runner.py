"""The session runner: one session of one participant, from the checks to the last survey.

``run_session(study_dir, pid, options=SessionOptions(...))`` (``studytool session run``):

1. lock the participant (``recordings/<pid>/.session.lock``; a second run is refused);
2. check everything before writing anything or greeting anybody: the editor and survey
   channels (an answer file must be readable), which session runs and whether it may run today
   (order, workday gap; an override needs a reason), r_d for an ``sc`` participant, and the
   backend (:meth:`BackendOpener.preflight`: its name and options; ``ros`` connects);
3. settle crashed attempts from the files (:mod:`studytool.study.settle`);
4. start (or resume) the session, then for each trial not yet complete: the factors it must
   have (:mod:`studytool.study.factors`, from the registry), a ``running`` row, the run through
   :func:`studytool.runtime.run_trial` with a :class:`~studytool.record.TrialRecorder`, and the
   row committed ``complete`` with the recording's summary and sha256 (one transaction);
5. after each trial the post-trial minute (its ``factor_history`` row marks it done): one
   recorded free-operation run (``free-t<j>.mcap``) with the chart of
   :mod:`studytool.study.window` open: ``teleop`` no chart, ``sc`` the updated factors of
   eqs. 14-16 (not editable), ``sc_user`` edits applied live while operating; its recording
   and the factors it leaves are committed in one transaction. Without free operation the
   chart (or the editor) is shown without operating;
6. the post-session survey (after the last session also the final questionnaire), one
   transaction each; then the session is ``complete`` and the experimenter gets a summary.

A resumed session says what it picks up; a session outside its window (session 1 before its
scheduled day, any session outside the protocol's gap) needs ``--override --reason``. A
withdrawn participant runs no session; one without the consent the protocol requires neither.
Practice (``--practice``, :mod:`studytool.study.practice`) reuses the runner's steps without
the registry. All backend creation of the study layer goes through :class:`BackendOpener`.

At about 640 lines this module is a little longer than the ~600 of the others, on purpose: it
is the session's steps, in the order above, one method each, so the sequence a participant
goes through reads in one file; everything a step needs is in its own module (settlement,
factors, channels, the post-trial window, admission, seeds, narration).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import date
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console

from studytool import __version__
from studytool.backends.base import FactorChart
from studytool.backends.factory import BackendRequest
from studytool.core.survey import FINAL_SESSION, POST_SESSION, SurveyItem
from studytool.core.trial import TrialSpec
from studytool.core.where import Where
from studytool.errors import BackendError, SessionError
from studytool.record import TrialMetadata, TrialRecorder
from studytool.runtime import RuntimeOptions, TickSink, run_trial
from studytool.study.admission import Overrides, check_participant, plan_session
from studytool.study.channels import (
    ChannelSpec,
    ParticipantChannels,
    Terminal,
    parse_channel,
)
from studytool.study.console import (
    ConsolePause,
    DeferredInterrupt,
    EndedEarly,
    EnterStops,
    LiveDisplay,
)
from studytool.study.factors import factors_for_next_trial, require_r_d, row_summary
from studytool.study.interact import show_factors
from studytool.study.narrate import resume_details, session_summary
from studytool.study.opener import BackendOpener, OperatorFor
from studytool.study.registry import AuditNote, Participant, SurveyAnswer
from studytool.study.seeds import derive_seed, operator_profile, practice_before
from studytool.study.settle import (
    complete_from_file,
    participant_lock,
    recover_participant,
    summary_of,
)
from studytool.study.studydir import Study, open_study
from studytool.study.window import Minute, Paced, PostTrialWindow, WindowSink
from studytool.types import ControlMode, Factors, TrialSummary

if TYPE_CHECKING:
    from studytool.sim.operator import OperatorProfile, Practice

# -- options --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SessionOptions:
    """How to run a session.

    ``editor``/``survey``: a :data:`~studytool.study.channels.ChannelSpec` (``Terminal()``,
    ``ScriptFile(path)``, ``Synthetic()``, ``VrChart()``; a string is parsed with
    :func:`~studytool.study.channels.parse_channel`). ``today``: the session date (default: the
    real date; ``simulate`` passes virtual dates). ``free_operation``: run the post-trial
    free-operation window (None: yes, except for synthetic participants on the sim backend).
    ``live``: show the rich live trial display. ``practice``: see the field. ``backend``: a
    validated
    :class:`~studytool.backends.factory.BackendRequest`, or a backend name whose
    ``backend_options`` (``KEY=VALUE`` strings) are validated here.
    """

    session: int | None = None
    backend: BackendRequest | str = "sim"
    editor: ChannelSpec = field(default_factory=Terminal)
    survey: ChannelSpec = field(default_factory=Terminal)
    override: bool = False
    reason: str | None = None
    today: date | None = None
    free_operation: bool | None = None
    live: bool = True
    backend_options: dict[str, str] = field(default_factory=dict)
    practice: bool = False
    """Run the session's trials and editor as practice: recorded to ``DIR/practice/``, no
    registry row (:mod:`studytool.study.practice`)."""

    def __post_init__(self) -> None:
        for name in ("editor", "survey"):
            value: object = getattr(self, name)
            if isinstance(value, str):
                object.__setattr__(self, name, parse_channel(value, option=f"--{name}"))
        if isinstance(self.backend, str):
            from studytool.backends.factory import parse_backend_request

            request = parse_backend_request(self.backend, self.backend_options)
            object.__setattr__(self, "backend", request)
        elif self.backend_options:
            raise BackendError(
                "SessionOptions: give backend options to parse_backend_request, not both"
            )

    @property
    def request(self) -> BackendRequest:
        """The validated backend request (``backend`` after ``__post_init__``)."""
        if isinstance(self.backend, BackendRequest):
            return self.backend
        raise BackendError("SessionOptions.backend was not validated")  # __post_init__ did


@dataclass(frozen=True, slots=True)
class SessionResult:
    pid: str
    session: int
    trials_run: int
    interrupted_recovered: int
    complete: bool
    practice_dir: Path | None = None
    """Where a practice run recorded (None: a real session)."""


# -- the runner ------------------------------------------------------------------------------------


class SessionRunner:
    """Runs one session of one participant (see the module docstring).

    The registry is reached through a few steps (:meth:`begin_run`, :meth:`complete_run`,
    :meth:`complete_minute`, :meth:`abandon_run`, :meth:`recording_dir`) that
    :class:`~studytool.study.practice.PracticeRunner` replaces.
    """

    def __init__(
        self, study: Study, participant: Participant, opts: SessionOptions, console: Console
    ) -> None:
        self.study = study
        self.p = participant
        self.opts = opts
        self.console = console
        self.reg = study.registry
        self.proto = study.protocol
        self.mode: ControlMode = self.proto.mode_of(participant.group)
        self._profile: OperatorProfile | None = None
        self.trials_run = 0
        self.opener = BackendOpener(
            study.config,
            opts.request,
            operator=self._operator,
            # a watchdog pause is printed at the terminal, and Enter resumes it there
            pause_handler=ConsolePause(console) if sys.stdin.isatty() else None,
        )
        self.channels = ParticipantChannels(
            opts.editor,
            opts.survey,
            console,
            backend=opts.request.name,
            study_seed=study.seed,
            profile=lambda: self.profile,
            rated_trials=self.rated_trials,
            chart_backend=lambda: self.opener.open_chart(self.proto.testbed_of(1)),
            window_s=self.proto.free_operation_s,
        )

    # participant-facing text goes through ``say`` only (never names the group or the mode)
    def say(self, text: str) -> None:
        self.console.print(text, markup=False, highlight=False)

    @property
    def profile(self) -> OperatorProfile:
        if self._profile is None:
            self._profile = operator_profile(self.study.seed, self.p)
        return self._profile

    def _operator(self, session: int, trial: int, testbed: str) -> tuple[OperatorProfile, Practice]:
        return self.profile, practice_before(self.reg, self.p.pid, session=session, testbed=testbed)

    def rated_trials(self, where: Where) -> list[TrialSummary]:
        """The trials a questionnaire is about: this session's (post-session) or all (final)."""
        done = self.reg.completed_trials(self.p.pid)
        if where.survey == FINAL_SESSION:
            return [row_summary(r) for r in done]
        return [row_summary(r) for r in done if r.session == where.session]

    # -- the session --------------------------------------------------------------------------
    def run(self) -> SessionResult:
        try:
            return self._run()
        finally:
            self.channels.close()  # the browser chart, if served

    def _run(self) -> SessionResult:
        self.channels.validate()
        check_participant(self.study, self.p)
        session, notes = self.plan()
        if self.mode == "sc":
            require_r_d(self.study)
        self.opener.preflight([self.proto.testbed_of(session)])
        url = self.channels.start_chart()  # --editor web: the same line for every group
        if url is not None:
            self.console.print(f"Settings chart (open it in a browser): {url}", markup=False)
        recovered = recover_participant(self.study, self.p.pid)
        self.start(session, notes)
        T = self.proto.trials_per_session
        for j in range(1, T + 1):
            done = {(r.session, r.trial) for r in self.reg.completed_trials(self.p.pid)}
            if (session, j) not in done:
                factors = factors_for_next_trial(self.study, self.p)
                self.channels.hide_chart(
                    factors, mode=self.mode, trial=f"{self.p.pid}/s{session}/t{j}"
                )
                self.say(f"\nTrial {j} of {T} (session {session}).")
                self.run_recorded(
                    session=session,
                    trial=j,
                    kind="trial",
                    factors=factors,
                    time_limit_s=self.proto.time_limit_s,
                )
                self.trials_run += 1
            self.post_trial(session, j)
        self.surveys(session)
        self.reg.complete_session(self.p.pid, session)
        self.say(f"\nSession {session} is complete. Thank you!")
        self.warn("\n" + "\n".join(session_summary(self.study, self.p.pid, session)))
        return SessionResult(self.p.pid, session, self.trials_run, recovered, True)

    def plan(self) -> tuple[int, list[AuditNote]]:
        """Which session runs and the overrides allowing it (:mod:`~studytool.study.admission`)."""
        overrides = Overrides(override=self.opts.override, reason=self.opts.reason, warn=self.warn)
        today = self.opts.today or date.today()
        return plan_session(
            self.study, self.p.pid, requested=self.opts.session, today=today, overrides=overrides
        )

    def warn(self, text: str) -> None:
        """Text for the experimenter (warnings, summaries)."""
        self.console.print(text, markup=False, highlight=False)

    def start(self, session: int, notes: Sequence[AuditNote]) -> None:
        """Begin (or resume) the session in the registry, then greet the participant."""
        if self.reg.session_row(self.p.pid, session) is not None:
            self.reg.resume_session(self.p.pid, session, notes=notes)
            self.say(f"Welcome back. Continuing session {session} of {self.proto.sessions}.")
            details = resume_details(
                self.study, self.p.pid, session, editable=self.mode == "sc_user"
            )
            if details:
                self.say("; ".join(details).capitalize() + ".")
            return
        self.reg.begin_session(
            self.p.pid,
            session,
            testbed=self.proto.testbed_of(session),
            session_date=self.opts.today or date.today(),
            override_reason=self.opts.reason if self.opts.override else None,
            notes=notes,
        )
        self.say(f"Welcome. This is session {session} of {self.proto.sessions}.")
        if session == 1 and self.proto.familiarisation_s > 0:
            self.say(
                f"Before the first trial there are {self.proto.familiarisation_s / 60:.0f} "
                "minutes to get familiar with the VR setup (no game)."
            )

    # -- the registry steps of a recorded run (practice replaces them) -----------------------
    def recording_dir(self, session: int) -> Path:
        return self.study.recording_dir(self.p.pid, session)

    def seed_for(self, session: int, trial: int, kind: str) -> int:
        """The run's seed: from the study seed and the trial (a re-run attempt repeats it)."""
        return derive_seed(self.study.seed, self.p.pid, kind, session, trial)

    def simulated(self) -> bool:
        """Whether a recording is of a simulation (labelled so in its metadata)."""
        return self.study.simulated or self.p.synthetic or self.opener.simulated

    def begin_run(
        self, session: int, trial: int, kind: str, seed: int, factors: Factors, final: Path
    ) -> tuple[int, int]:
        """A ``running`` row before anything is recorded: (row id, attempt number)."""
        row = self.reg.begin_attempt(
            self.p.pid,
            session,
            trial,
            kind=kind,
            testbed=self.proto.testbed_of(session),
            mode=self.mode,
            seed=seed,
            factors=factors,
            path=str(final.relative_to(self.study.dir)),
        )
        return row.id, row.attempt

    def complete_run(
        self, row_id: int, summary: TrialSummary, final: Path, *, kind: str, outcome: str | None
    ) -> None:
        action = "trial_complete" if kind == "trial" else "free_op_end"
        complete_from_file(self.reg, row_id, summary, final, action=action, outcome=outcome)

    def complete_minute(
        self,
        row_id: int,
        summary: TrialSummary,
        final: Path,
        *,
        outcome: str | None,
        minute: Minute,
        after: Factors,
    ) -> None:
        """The window's recording and the factors it leaves, in one transaction."""
        from studytool.fileio import file_sha256

        self.reg.complete_post_trial(
            row_id,
            summary,
            sha256=file_sha256(final),
            outcome=outcome,
            source=minute.source_of(after),
            factors=after,
        )

    def abandon_run(self) -> None:
        """A run failed or was interrupted: settle its row from the files, as a resume would."""
        recover_participant(self.study, self.p.pid)

    # -- one recorded run (a trial or a free-operation window) ------------------------------
    def _sinks(
        self,
        final: Path,
        session: int,
        trial: int,
        kind: str,
        factors: Factors,
        attempt: int,
        time_limit_s: float,
        *,
        display: bool,
    ) -> list[TickSink]:
        tc = self.study.config.trial_config(self.proto.testbed_of(session))
        metadata = TrialMetadata(
            controller=tc.params,
            controller_name=tc.controller_name,
            files_sha256=tc.files_sha256,
            wire_radius_m=tc.wire_radius_m,
            study_id=self.study.study_id,
            participant=self.p.pid,
            session=session,
            trial=trial,
            testbed=self.proto.testbed_of(session),
            protocol_sha256=self.reg.get_meta("protocol_sha256") or "",
            mode=self.mode,
            group=self.p.group,
            # the sim backend drives a synthetic operator: no person is in the loop
            simulated=self.simulated(),
            factors=factors,
            rate_hz=self.proto.rate_hz,
            studytool_version=__version__,
            attempt=attempt,
            kind=kind,  # type: ignore[arg-type]
            extra={"practice": "1"} if self.opts.practice else {},
        )
        sinks: list[TickSink] = [TrialRecorder(final, metadata)]
        if display:
            what = "Trial" if kind == "trial" else "Free operation"
            sinks.append(
                LiveDisplay(self.console, title=f"{what} {trial}", time_limit_s=time_limit_s)
            )
        return sinks

    def run_recorded(
        self,
        *,
        session: int,
        trial: int,
        kind: str,
        factors: Factors,
        time_limit_s: float,
        minute: Minute | None = None,
    ) -> TrialSummary:
        """Record one trial, or one free-operation window (``minute``: the post-trial minute
        with its chart, see :class:`Minute`)."""
        testbed = self.proto.testbed_of(session)
        rec_dir = self.recording_dir(session)
        rec_dir.mkdir(parents=True, exist_ok=True)
        final = rec_dir / (f"t{trial}.mcap" if kind == "trial" else f"free-t{trial}.mcap")
        seed = self.seed_for(session, trial, kind)
        row_id, attempt = self.begin_run(session, trial, kind, seed, factors, final)
        window: PostTrialWindow | None = None
        typing = False
        try:
            backend = self.opener.open(session, trial, testbed)
            if minute is not None and minute.shows_chart:
                chart = backend if isinstance(backend, FactorChart) else None
                window = self.channels.window(summary=minute.summary, chart=chart)
                typing = minute.editable and self.channels.live_terminal
                if typing and not backend.realtime:
                    backend = Paced(backend)  # a person types: the minute is a real minute
            sinks = self._sinks(
                final,
                session,
                trial,
                kind,
                factors,
                attempt,
                time_limit_s,
                display=self.opts.live and not typing,
            )
            live_view = self.opener.live_view(backend)
            if live_view is not None:
                sinks.append(live_view)
        except BaseException:
            self.abandon_run()
            raise
        spec = TrialSpec(
            testbed=testbed,
            mode=self.mode,
            factors=factors,
            rate_hz=self.proto.rate_hz,
            time_limit_s=time_limit_s,
            seed=seed,
            label=f"{self.p.pid}/s{session}/t{trial}",
            extra={"kind": kind},
        )
        stopper: EnterStops | None = None
        if kind == "free_operation" and self.channels.enter_ends_free_operation and not typing:
            stopper = EnterStops()
            sinks.append(stopper)
        if window is not None and minute is not None:
            sinks.append(WindowSink(window, minute))
        live = window if (window is not None and minute is not None and minute.editable) else None
        outcome: str | None = None
        try:
            with DeferredInterrupt() as gate:
                summary = run_trial(
                    backend,
                    spec,
                    sinks=[gate, *sinks],
                    options=RuntimeOptions(controller=self.study.config.controller_params(testbed)),
                    live_factors=live,
                )
        except EndedEarly:
            # Enter, or the participant's confirmation, ended the free-operation window: the
            # file is final (marked interrupted by the recorder); the window counts as done,
            # with the outcome 'ended_early'.
            s_file = summary_of(final)
            if s_file is None:
                self._close(window)
                self.abandon_run()
                raise SessionError(f"{final}: free-operation recording unreadable") from None
            summary, outcome = s_file, "ended_early"
        except BaseException:
            # Ctrl-C or a crash inside the run: the recorder has finalised the file with an
            # interrupted summary (or left a .part); settle the row now, as a resume would.
            # An open window is closed and its edits are dropped.
            self._close(window)
            self.abandon_run()
            raise
        finally:
            if stopper is not None:
                stopper.stop()
        if minute is not None:
            after = self._close(window) if window is not None else minute.proposed
            self.complete_minute(
                row_id, summary, final, outcome=outcome, minute=minute, after=after
            )
        else:
            self.complete_run(row_id, summary, final, kind=kind, outcome=outcome)
        return summary

    @staticmethod
    def _close(window: PostTrialWindow | None) -> Factors:
        if window is None:
            return Factors()
        return window.close()

    # -- the post-trial step ------------------------------------------------------------------
    def post_trial(self, session: int, trial: int) -> None:
        """The post-trial minute after trial ``trial`` (nothing when its factor update is
        already in the registry: it was done before an interruption)."""
        if any(
            s.session == session and s.trial == trial for s in self.reg.factor_history(self.p.pid)
        ):
            return
        this = next(
            r
            for r in self.reg.completed_trials(self.p.pid)
            if r.session == session and r.trial == trial
        )
        sc = self.mode == "sc"
        proposed = factors_for_next_trial(self.study, self.p) if sc else this.factors
        if this.source == "import":
            # its post-trial minute happened in the lab: the factors it leaves are the sc
            # update, else those it ran with (an edit made in the lab comes with the next
            # imported trial's --factors)
            self.reg.record_factors(self.p.pid, session, trial, source="import", factors=proposed)
            return
        self.minute(
            Minute(
                where=Where(self.p.pid, session, trial=trial),
                before=this.factors,
                proposed=proposed,
                shows_chart=self.mode != "teleop",
                editable=self.mode == "sc_user",
                source={"teleop": "unchanged", "sc": "sc"}.get(self.mode),
                summary=row_summary(this),
            )
        )

    def minute(self, m: Minute) -> None:
        """Run the post-trial minute ``m``: with free operation, the recorded window with the
        chart open (edits applied live); without, the chart or the editor alone."""
        assert m.where.trial is not None
        session, trial = m.where.session, m.where.trial
        if self.free_operation_enabled() and self.proto.free_operation_s > 0:
            if m.editable:
                self.say(
                    f"\nFor the next {self.proto.free_operation_s:.0f} s you may move the robot "
                    "without the game and change the settings for the next trial; try them as "
                    "you go."
                )
            else:
                self.say(
                    f"\nFree operation: move the robot without the game for up to "
                    f"{self.proto.free_operation_s:.0f} s."
                )
            self.run_recorded(
                session=session,
                trial=trial,
                kind="free_operation",
                factors=m.proposed,
                time_limit_s=self.proto.free_operation_s,
                minute=m,
            )
            return
        after = m.proposed
        if m.editable:
            self.say("\nYou may now change the settings for the next trial.")
            after = self.channels.editor().edit(m.before, summary=m.summary, where=m.where)
        elif m.shows_chart:
            show_factors(self.channels.viewer(), m.proposed, title="Settings for the next trial")
            self.channels.show_chart(m.proposed, mode=self.mode, trial=str(m.where))
        self.record_factors(m, after)

    def record_factors(self, m: Minute, after: Factors) -> None:
        assert m.where.trial is not None
        self.reg.record_factors(
            self.p.pid, m.where.session, m.where.trial, source=m.source_of(after), factors=after
        )

    def free_operation_enabled(self) -> bool:
        if self.opts.free_operation is not None:
            return self.opts.free_operation
        return not (self.opener.simulated and self.channels.synthetic_editor)

    # -- surveys ------------------------------------------------------------------------------
    def surveys(self, session: int) -> None:
        group = self.p.group
        pid = self.p.pid
        asks: list[tuple[str, tuple[SurveyItem, ...], str, Where]] = [
            (
                str(session),
                self.proto.post_session_items(group),
                "About this session",
                Where(pid, session, survey=POST_SESSION),
            )
        ]
        if session == self.proto.sessions:
            asks.append(
                (
                    FINAL_SESSION,
                    self.proto.final_items(group),
                    "About the whole study",
                    Where(pid, session, survey=FINAL_SESSION),
                )
            )
        for key, items, title, where in asks:
            have = self.reg.survey_answers(pid, key)
            if not items or all(i.id in have for i in items):
                continue
            self.say(f"\n{title}")
            answers = self.channels.survey().answer(items, where=where)
            self.reg.store_survey(
                pid, key, [SurveyAnswer(i.id, i.instrument, answers[i.id]) for i in items]
            )


def run_session(
    study_dir: Path, pid: str, *, options: SessionOptions, console: Console | None = None
) -> SessionResult:
    """Run (or resume) the next session of ``pid`` (or ``options.session``); see the module
    doc. ``options.practice``: a practice run instead (:mod:`studytool.study.practice`)."""
    con = console or Console()
    with open_study(study_dir) as study:
        participant = study.registry.participant(pid)
        with participant_lock(study, pid):
            if options.practice:
                from studytool.study.practice import PracticeRunner

                return PracticeRunner(study, participant, options, con).run()
            return SessionRunner(study, participant, options, con).run()


__all__ = [
    "BackendOpener",
    "Minute",
    "OperatorFor",
    "SessionOptions",
    "SessionResult",
    "SessionRunner",
    "run_session",
]
