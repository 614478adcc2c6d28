"""Survey items and standard instruments: what a questionnaire asks and on which scale.

One definition for every layer: the protocol loader builds them (``study.protocol``), the survey
screens ask them (``study.interact``) and the synthetic participant answers them
(``sim.policies.SurveyPolicy``).
"""

from __future__ import annotations

from dataclasses import dataclass

POST_SESSION = "post_session"
"""The questionnaire after every session: the ``instrument`` of the protocol's post-session
items and the ``Where.survey`` of that questionnaire."""

FINAL_SESSION = "final"
"""The questionnaire after the last session: the ``instrument`` of its items, its
``Where.survey`` and the ``session`` key its answers are stored under (post-session answers
use the session number, ``"1"`` .. ``"N"``)."""

ITEM_KINDS: tuple[str, ...] = ("skill", "success", "difficulty", "workload", "agree")
"""How an item relates to performance: ``skill``/``success`` (higher = better),
``difficulty``/``workload`` (higher = worse), ``agree`` (a Likert statement)."""


@dataclass(frozen=True, slots=True)
class SurveyItem:
    """One survey question answered on an integer scale ``[low, high]`` in steps of ``step``.

    ``groups``: the groups that are asked (empty: everybody). ``instrument``: the questionnaire
    it came from (``post_session``, ``final`` or a standard instrument such as ``nasa-tlx``).
    ``kind``: one of :data:`ITEM_KINDS`.
    """

    id: str
    text: str
    low: int
    high: int
    step: int = 1
    groups: tuple[str, ...] = ()
    instrument: str = ""
    anchors: tuple[str, str] = ("", "")
    kind: str = "agree"

    def valid(self, value: int) -> bool:
        """True when ``value`` is on the item's scale."""
        return self.low <= value <= self.high and (value - self.low) % self.step == 0

    def nearest(self, value: float) -> int:
        """The point of the scale nearest to ``value`` (clipped to ``[low, high]``)."""
        steps = round((value - self.low) / self.step)
        top = (self.high - self.low) // self.step
        return self.low + self.step * min(max(steps, 0), top)

    def asked_of(self, group: str) -> bool:
        return not self.groups or group in self.groups


@dataclass(frozen=True, slots=True)
class Instrument:
    """A standard questionnaire (e.g. raw NASA-TLX), scored as the unweighted mean of items."""

    name: str
    items: tuple[SurveyItem, ...]
    score: str = "mean"
