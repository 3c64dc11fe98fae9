"""Gait phases of a contact plan, and the instants of a push within them.

A gait phase is a maximal interval during which the same feet (``rectangle`` contacts) are
on the ground: *double support* (``ds``, two feet or more), *single support* (``ss``, one)
or *flight* (``fl``, none). Phases of each kind are numbered from 1 in time order, so the
closed-loop ``walk`` has ``ds1 ss1 ds2 ss2 ds3 ss3 ds4``. Hand contacts do not split a
phase; a phase records which hands touch the environment at its midpoint (``braced``).

A push moment is a fraction of a phase, e.g. ``ss2@50%`` is the middle of the second
single support: the robustness campaign pushes at 25, 50 and 75 % of each phase.
"""

from __future__ import annotations

from dataclasses import dataclass

from mcwalk.controller.contact_plan import ContactPlan
from mcwalk.errors import InputError

#: Phase kinds, by number of feet in contact: 0 -> flight, 1 -> single, 2+ -> double.
PHASE_KINDS = ("fl", "ss", "ds")
#: Fractions of a phase at which the campaign pushes.
DEFAULT_FRACTIONS = (0.25, 0.5, 0.75)


@dataclass(frozen=True)
class GaitPhase:
    """One gait phase.

    Attributes:
        kind: ``ds``, ``ss`` or ``fl``.
        index: Number of this phase among the phases of its kind, from 1.
        start: Start, in [s].
        end: End, in [s].
        feet: Names of the feet in contact.
        hands: Names of the hand contacts active at the phase's midpoint.
    """

    kind: str
    index: int
    start: float
    end: float
    feet: tuple[str, ...]
    hands: tuple[str, ...]

    @property
    def label(self) -> str:
        """``ds1``, ``ss2``, ..."""
        return f"{self.kind}{self.index}"

    def time_at(self, fraction: float) -> float:
        """The instant at ``fraction`` (0 to 1) of the phase, in [s]."""
        return self.start + fraction * (self.end - self.start)


@dataclass(frozen=True)
class PushMoment:
    """An instant within a gait phase.

    Attributes:
        phase: The gait phase.
        fraction: Where in the phase, 0 (start) to 1 (end).
        time_s: The instant, in [s].
    """

    phase: GaitPhase
    fraction: float
    time_s: float

    @property
    def label(self) -> str:
        """``ss2@50%``."""
        return f"{self.phase.label}@{round(100 * self.fraction)}%"


def gait_phases(plan: ContactPlan) -> list[GaitPhase]:
    """Split a contact plan into gait phases (see the module docstring).

    Args:
        plan: The scenario's contact plan.

    Returns:
        The phases in time order, covering ``[0, plan.duration]``.
    """
    feet = [c for c in plan.contacts if c.kind == "rectangle"]
    hands = [c for c in plan.contacts if c.kind != "rectangle"]
    cuts = {0.0, plan.duration}
    for contact in feet:
        for p in contact.phases:
            cuts.update(t for t in (p.start, p.end) if 0.0 <= t <= plan.duration)
    edges = sorted(cuts)
    segments: list[tuple[float, float, tuple[str, ...]]] = []
    for start, end in zip(edges[:-1], edges[1:], strict=True):
        if end - start < 1e-9:
            continue
        mid = 0.5 * (start + end)
        on = tuple(c.name for c in feet if c.active_phase(mid, plan.duration) is not None)
        if segments and segments[-1][2] == on:
            segments[-1] = (segments[-1][0], end, on)
        else:
            segments.append((start, end, on))
    counts = dict.fromkeys(PHASE_KINDS, 0)
    phases = []
    for start, end, on in segments:
        kind = PHASE_KINDS[min(len(on), 2)]
        counts[kind] += 1
        mid = 0.5 * (start + end)
        braced = tuple(c.name for c in hands if c.active_phase(mid, plan.duration) is not None)
        phases.append(GaitPhase(kind, counts[kind], start, end, on, braced))
    return phases


def push_moments(plan: ContactPlan, selection: tuple[str, ...] = ("ds2", "ss2"),
                 fractions: tuple[float, ...] = DEFAULT_FRACTIONS) -> list[PushMoment]:
    """The instants at ``fractions`` of the selected gait phases.

    Args:
        plan: The scenario's contact plan.
        selection: Phase labels (``ds2``) or kinds (``ds``: every double support).
        fractions: Fractions of each phase, each in [0, 1].

    Returns:
        The moments, in the order of ``selection`` then ``fractions``.

    Raises:
        InputError: A label that names no phase of this plan, or a fraction outside [0, 1].
    """
    phases = gait_phases(plan)
    for f in fractions:
        if not 0.0 <= f <= 1.0:
            raise InputError(f"--fractions: {f} is not in [0, 1]")
    moments = []
    for wanted in selection:
        chosen = [p for p in phases if wanted in (p.label, p.kind)]
        if not chosen:
            raise InputError(f"--phases: no gait phase '{wanted}' in this scenario. "
                             f"Available phases: {', '.join(p.label for p in phases)} "
                             f"(or a kind: {', '.join(PHASE_KINDS)})")
        moments += [PushMoment(p, f, p.time_at(f)) for p in chosen for f in fractions]
    return moments
