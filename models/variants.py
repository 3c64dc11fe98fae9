"""Named actuator variants: the URDF's effort limits, or those limits scaled per group.

A scenario selects one with ``[robot] variant = "NAME"`` (``Scenario.robot_variant``). A
variant scales both the position actuator's ``forcerange`` and the joint's
``actuatorfrcrange`` (MuJoCo clamps with both); gains and all else stay as in ``default``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from mcwalk.errors import ModelError, UnknownNameError

from .constants import EFFORT_LIMITS, JOINT_GROUPS, JOINT_NAMES

DEFAULT_VARIANT = "default"


@dataclass(frozen=True)
class ActuatorVariant:
    """Per-group scales of the URDF effort limits.

    Attributes:
        name: Name of the variant (``default``, ``strong``, ...).
        description: Why it exists, one line (logged with every run).
        group_scales: Joint group (a key of ``JOINT_GROUPS``) mapped to its scale [-].
    """

    name: str
    description: str
    group_scales: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for group, factor in self.group_scales.items():
            if group not in JOINT_GROUPS:
                raise UnknownNameError("joint group", group, sorted(JOINT_GROUPS))
            if not factor > 0.0:
                raise ModelError(f"variant '{self.name}': scale of '{group}' must be > 0, "
                                 f"got {factor}")

    def scale(self, joint: str) -> float:
        """Scale of ``joint``'s effort limit (the product over the groups holding it)."""
        value = 1.0
        for group, factor in self.group_scales.items():
            if joint in JOINT_GROUPS[group]:
                value *= factor
        return value

    def effort_limits(self) -> dict[str, float]:
        """Effort limit of every joint, in [N m], in MJCF joint order."""
        return {j: EFFORT_LIMITS[j] * self.scale(j) for j in JOINT_NAMES}


VARIANTS: Mapping[str, ActuatorVariant] = MappingProxyType({
    v.name: v for v in (
        ActuatorVariant(DEFAULT_VARIANT, "URDF effort limits"),
        ActuatorVariant("strong", "knees x2, hip yaw x2, ankle pitch x1.5 (deep squats, steps)",
                        MappingProxyType({"knees": 2.0, "hip_yaw": 2.0, "ankle_pitch": 1.5})),
        ActuatorVariant("jump", "all leg joints x3 (push-off and landing of a jump)",
                        MappingProxyType({"legs": 3.0})),
    )
})


def get_variant(name: str | None) -> ActuatorVariant:
    """The variant called ``name`` (``None`` means ``default``).

    Raises:
        UnknownNameError: No such variant; the message lists the available ones.
    """
    key = DEFAULT_VARIANT if name is None else name
    if key not in VARIANTS:
        raise UnknownNameError("robot variant", key, sorted(VARIANTS))
    return VARIANTS[key]
