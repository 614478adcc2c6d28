"""What a synthetic participant decides between trials: a ``sc_user`` participant's factor
edits after each trial (:class:`FactorEditingPolicy`) and the questionnaire answers
(:class:`SurveyPolicy`), both from their own :class:`~studytool.sim.operator.OperatorProfile`
and results, never from the group (the study runner's synthetic editor and survey).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from studytool.core.survey import SurveyItem
from studytool.errors import SimulationError
from studytool.sim.operator import OperatorProfile
from studytool.types import Factors, TrialSummary


class FactorEditingPolicy:
    """A ``sc_user`` participant's edits after a trial (one or two factors, steps of 0.05).

    Rules (what went wrong -> what a participant asks for), with individual preferences:
    a fatal failure or >= 3 collisions -> more safety or more depth assistance (preference
    ``edit_prefer_depth``) and, half of the time, less speed; 2 collisions -> one of those
    with probability ``edit_activity / 2``; a clean trial (<= 1 collision) slower than the
    participant's ``target_time_s`` -> more speed (and sometimes more responsiveness); a clean,
    fast trial -> usually no change, sometimes less assistance (depth or safety down).
    """

    def __init__(self, profile: OperatorProfile) -> None:
        self.profile = profile

    def edit(self, factors: Factors, summary: TrialSummary, rng: np.random.Generator) -> Factors:
        p = self.profile
        out = factors
        bad = summary.fatal or summary.collisions >= 3
        if bad or (summary.collisions == 2 and rng.random() < p.edit_activity / 2):
            first = "depth" if rng.random() < p.edit_prefer_depth else "safety"
            out = out.stepped(first, +1)
            if bad and rng.random() < 0.5:
                out = out.stepped("speed", -1)
        elif summary.collisions <= 1:
            if summary.time_s > p.target_time_s and rng.random() < p.edit_activity:
                out = out.stepped("speed", +1)
                if rng.random() < 0.3:
                    out = out.stepped("responsiveness", +1)
            elif rng.random() < 0.2 * p.edit_activity:
                out = out.stepped("depth" if rng.random() < 0.5 else "safety", -1)
        return out


class SurveyPolicy:
    """Post-session ratings and final questionnaire answers that follow own performance.

    Performance score q in [0, 1] of the rated trials: the mean of a time score
    ``clip(1.5 - time / target_time, 0, 1)`` and a collision score ``exp(-collisions / 2)``,
    fatal trials scoring 0. A rating is ``min + q (max - min)`` for skill/success, the mirror
    for difficulty/workload, the scale's middle for other kinds, plus the participant's
    ``survey_bias`` and ``survey_noise`` (both in scale points of a 10-point scale, scaled to
    the item's range), rounded to the nearest point of the scale (its ``step``: raw NASA-TLX
    is 0-100 in steps of 5) and clipped to it. Item kinds: see
    :data:`studytool.core.survey.ITEM_KINDS`; an unknown kind is answered around the middle.
    """

    def __init__(self, profile: OperatorProfile | None = None) -> None:
        self.profile = profile or OperatorProfile()

    def answer(
        self,
        items: Sequence[SurveyItem],
        history: Sequence[TrialSummary],
        rng: np.random.Generator,
    ) -> dict[str, int]:
        p = self.profile
        if history:
            scores = []
            for s in history:
                if s.fatal:
                    scores.append(0.0)
                    continue
                ts = min(max(1.5 - s.time_s / p.target_time_s, 0.0), 1.0)
                scores.append(0.5 * ts + 0.5 * math.exp(-s.collisions / 2.0))
            q = float(np.mean(scores))
        else:
            q = 0.5
        out: dict[str, int] = {}
        for item in items:
            lo, hi = int(item.low), int(item.high)
            if hi <= lo or item.step < 1:
                raise SimulationError(
                    f"survey item {item.id!r}: expected low < high and step >= 1, got "
                    f"{lo}-{hi} in steps of {item.step}"
                )
            span = hi - lo
            kind = item.kind.lower()
            if kind in ("skill", "success"):
                base = lo + q * span
            elif kind in ("difficulty", "workload"):
                base = hi - q * span
            else:
                base = lo + 0.5 * span + 0.25 * span * (q - 0.5)
            noisy = base + (p.survey_bias + p.survey_noise * rng.standard_normal()) * span / 9.0
            out[item.id] = item.nearest(noisy)
        return out


__all__ = ["FactorEditingPolicy", "SurveyPolicy"]
