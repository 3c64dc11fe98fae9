"""Options of the FPP-SCA planner (Section 4), validated from a plain mapping."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from mcwalk.controller.cone_facets import GENERATOR_CHOICES
from mcwalk.errors import InputError

SLACK_PENALTIES: tuple[str, ...] = ("l1", "squared")
TERMINAL_MODES: tuple[str, ...] = ("soft", "hard")
METHODS: tuple[str, ...] = ("socp",)


@dataclass(frozen=True)
class FppScaOptions:
    """Options of :class:`~mcwalk.controller.fpp_sca.FppScaPlanner`.

    Attributes:
        q_tracking: ``Q1`` of (13), in [1/m^2] (paper: 1).
        q_jerk: ``Q2`` of (13), in [s^6/m^2] (paper: 1e-4).
        slack_weight: ``lambda`` of (15) (paper: 1e4), per [m/s^2] of slack (l1) or per
            its square (squared).
        slack_penalty: ``l1`` (exact penalty of FPP-SCA's reference [13]; default: it
            drives the slack to zero) or ``squared`` (the paper's ``lambda sum s^2``).
        max_successions: At most this many successions of (15) (paper: 5).
        relative_tolerance: Stop when ``|J2_n - J2_{n-1}| <= tol |J2_n|`` (and the slack
            is below ``slack_tolerance``).
        slack_tolerance: Largest final slack, in [m/s^2] (a distance of ``g - xdd`` to a
            facet plane), for the plan to count as feasible. Default ``1e-3 |g|``... see
            :attr:`balance_tolerance`; ``None`` means ``balance_tolerance * |g|``.
        balance_tolerance: The oracle's residual must stay below this fraction of
            ``M |g|`` at every step ``i >= 1``.
        generators: ``paper`` (single support: 4 vertices, double support: top and bottom
            point of each foot) or ``all`` (every active point) as the cone's generators.
        terminal: ``soft`` (``Q_f |x_K - x_f|^2`` added to J2) or ``hard`` (``x_K = x_f``).
        terminal_weight: ``Q_f``, in [1/m^2].
        method: ``socp``: the convex restriction (15) solved with Clarabel.
        min_clearance: Addition to (13), in [m]: the CoM stays at least this far out of
            every active contact's surface (``n_j . (x - c_j) >= min_clearance``, the
            half-space part of the friction-cone assumption behind (4)); ``None``: off.
        on_infeasible: ``raise`` an :class:`~mcwalk.errors.InfeasibleError` when steps stay
            unbalanced, or ``return`` the last succession's plan marked infeasible (the MPC:
            from a measured state that no plan can balance at once, the plan that violates
            balance least is still the best next command).
        clarabel_settings: Overrides of Clarabel's settings (e.g. ``{"max_iter": 50}``).
        stall_decrease: From the third succession on, stop when the largest slack is above
            ``stall_factor`` times the slack tolerance and fell by less than this fraction
            in the last succession: the plan stays infeasible, judged as such without the
            remaining successions (0: never). Over the closed-loop runs of `walk`,
            `walk-hand`, `stairs-hand` and `jump` every tick stopped so would still have
            been infeasible after 5 successions (48 of 49 infeasible ticks stopped).
        stall_factor: See ``stall_decrease``.
    """

    q_tracking: float = 1.0
    q_jerk: float = 1e-4
    slack_weight: float = 1e4
    slack_penalty: str = "l1"
    max_successions: int = 5
    relative_tolerance: float = 1e-3
    slack_tolerance: float | None = None
    balance_tolerance: float = 0.01
    generators: str = "paper"
    terminal: str = "soft"
    terminal_weight: float = 10.0
    method: str = "socp"
    min_clearance: float | None = 0.1
    clarabel_settings: Mapping[str, Any] | None = None
    on_infeasible: str = "raise"
    stall_decrease: float = 0.05
    stall_factor: float = 2.0

    def __post_init__(self) -> None:
        for name in ("q_tracking", "slack_weight", "relative_tolerance", "balance_tolerance"):
            _positive(name, getattr(self, name))
        _positive("stall_factor", self.stall_factor)
        if not (isinstance(self.stall_decrease, int | float)
                and not isinstance(self.stall_decrease, bool)
                and 0.0 <= self.stall_decrease < 1.0):
            raise InputError(f"fpp-sca option 'stall_decrease' must be a number in [0, 1), "
                             f"got {self.stall_decrease!r}")
        for name in ("q_jerk", "terminal_weight"):
            _positive(name, getattr(self, name), allow_zero=True)
        if self.slack_tolerance is not None:
            _positive("slack_tolerance", self.slack_tolerance)
        if self.min_clearance is not None:
            _positive("min_clearance", self.min_clearance, allow_zero=True)
        if isinstance(self.max_successions, bool) or not isinstance(self.max_successions, int) \
                or self.max_successions < 1:
            raise InputError(f"fpp-sca option 'max_successions' must be an integer >= 1, "
                             f"got {self.max_successions!r}")
        if self.on_infeasible not in ("raise", "return"):
            raise InputError(f"fpp-sca option 'on_infeasible' must be one of raise, return, "
                             f"got {self.on_infeasible!r}")
        for name, choices in (("slack_penalty", SLACK_PENALTIES), ("terminal", TERMINAL_MODES),
                              ("generators", GENERATOR_CHOICES), ("method", METHODS)):
            if getattr(self, name) not in choices:
                raise InputError(f"fpp-sca option '{name}' must be one of "
                                 f"{', '.join(choices)}, got {getattr(self, name)!r}")
        if self.clarabel_settings is not None and not isinstance(self.clarabel_settings,
                                                                 Mapping):
            raise InputError("fpp-sca option 'clarabel_settings' must be a table")

    @classmethod
    def from_mapping(cls, options: Mapping[str, Any] | None) -> FppScaOptions:
        """Build options from a mapping (e.g. a scenario's ``[planner.fpp_sca]`` table).

        Raises:
            InputError: A key is not an option (the message lists the valid ones) or a
                value is out of range.
        """
        names = [f.name for f in fields(cls)]
        values = dict(options or {})
        for key in values:
            if key not in names:
                raise InputError(f"unknown fpp-sca option '{key}'. Available options: "
                                 f"{', '.join(names)}")
        return cls(**values)

    def slack_limit(self, gravity_norm: float) -> float:
        """The slack tolerance in [m/s^2] (default ``balance_tolerance * |g|``)."""
        if self.slack_tolerance is not None:
            return float(self.slack_tolerance)
        return self.balance_tolerance * gravity_norm


def _positive(name: str, value: Any, allow_zero: bool = False) -> None:
    ok = (not isinstance(value, bool) and isinstance(value, int | float)
          and math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0))
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise InputError(f"fpp-sca option '{name}' must be a finite number {bound}, "
                         f"got {value!r}")
