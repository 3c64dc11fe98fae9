"""The topics of an mcwalk MCAP log and the JSON schemas of those that are not Foxglove's.

One place for the names that the recorder writes and the reader, replay and the Foxglove
layout rely on. ``/tf`` and ``/scene`` use Foxglove's own protobuf schemas
(``foxglove.FrameTransforms``, ``foxglove.SceneUpdate``) so the 3D panel shows them as-is;
every other topic is JSON with a named JSON schema (``mcwalk.*``) so that Foxglove's plot
panel can address its fields (``/mpc.solve_ms``) and so that the reader needs no protobuf
decoder. Each JSON message carries ``t``, the simulation time in [s], which is also its
MCAP log time (in [ns]).
"""

from __future__ import annotations

from typing import Any, Final

TF: Final = "/tf"
SCENE: Final = "/scene"
JOINT_STATES: Final = "/joint_states"
QPOS: Final = "/qpos"
COM_MEASURED: Final = "/com/measured"
COM_REFERENCE: Final = "/com/reference"
COM_PLAN: Final = "/com/plan"
ZMP: Final = "/zmp"
MPC: Final = "/mpc"
IK: Final = "/ik"
CONTACTS: Final = "/contacts"
BALANCE: Final = "/balance"
STATUS: Final = "/status"
SUMMARY: Final = "/summary"

METADATA_NAME: Final = "mcwalk"
"""Name of the MCAP metadata record holding the run's provenance."""

MODEL_ATTACHMENT: Final = "model.xml"
SCENARIO_ATTACHMENT: Final = "scenario.toml"
REQUIRED_ATTACHMENTS: Final = (MODEL_ATTACHMENT, SCENARIO_ATTACHMENT)
ASSET_PREFIX: Final = "assets/"
"""Attachments named ``assets/<file>`` are the MJCF's mesh and texture files."""

_VEC3: dict[str, Any] = {
    "type": "object",
    "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}},
    "required": ["x", "y", "z"],
}
_NUM_ARRAY: dict[str, Any] = {"type": "array", "items": {"type": "number"}}
_T: dict[str, Any] = {"type": "number", "description": "simulation time [s]"}


def _object(title: str, properties: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": {"t": _T, **properties},
        "required": ["t", *required],
    }


JSON_SCHEMAS: Final[dict[str, tuple[str, dict[str, Any]]]] = {
    JOINT_STATES: ("mcwalk.JointStates", _object("mcwalk.JointStates", {
        "name": {"type": "array", "items": {"type": "string"}},
        "position": {**_NUM_ARRAY, "description": "[rad] or [m]"},
        "velocity": {**_NUM_ARRAY, "description": "[rad/s] or [m/s]"},
        "effort": {**_NUM_ARRAY, "description": "[N m] or [N]"},
    }, ["name", "position", "velocity", "effort"])),
    QPOS: ("mcwalk.Qpos", _object("mcwalk.Qpos", {
        "qpos": {**_NUM_ARRAY, "description": "MuJoCo qpos, free joint first"},
    }, ["qpos"])),
    COM_MEASURED: ("mcwalk.CoMState", _object("mcwalk.CoMState", {
        "position": {**_VEC3, "description": "CoM position in world [m]"},
        "velocity": {**_VEC3, "description": "CoM velocity in world [m/s]"},
    }, ["position", "velocity"])),
    COM_REFERENCE: ("mcwalk.CoMState", _object("mcwalk.CoMState", {
        "position": {**_VEC3, "description": "CoM reference given to the IK, world [m]"},
        "velocity": {**_VEC3, "description": "CoM reference velocity, world [m/s]"},
    }, ["position", "velocity"])),
    COM_PLAN: ("mcwalk.CoMPlan", _object("mcwalk.CoMPlan", {
        "times": {**_NUM_ARRAY, "description": "plan instants, simulation time [s]"},
        "positions": {"type": "array", "items": _NUM_ARRAY,
                      "description": "planned CoM positions in world [m], (K+1, 3)"},
        "current": {**_VEC3, "description": "the plan interpolated at t [m]"},
    }, ["times", "positions", "current"])),
    ZMP: ("mcwalk.Zmp", _object("mcwalk.Zmp", {
        "position": {**_VEC3, "description": "projected ZMP (10) in world [m]"},
    }, ["position"])),
    MPC: ("mcwalk.MpcTick", _object("mcwalk.MpcTick", {
        "status": {"type": "string"},
        "iterations": {"type": "integer"},
        "solve_ms": {"type": "number", "description": "[ms]"},
        "objective": {"type": ["number", "null"]},
        "max_slack": {"type": "number"},
        "failures": {"type": "integer", "description": "failures so far in the run"},
    }, ["status", "iterations", "solve_ms", "objective", "max_slack", "failures"])),
    IK: ("mcwalk.IkTick", _object("mcwalk.IkTick", {
        "status": {"type": "string"},
        "solve_ms": {"type": "number", "description": "[ms]"},
    }, ["status", "solve_ms"])),
    CONTACTS: ("mcwalk.Contacts", _object("mcwalk.Contacts", {
        "contacts": {"type": "array", "items": {
            "type": "object",
            "properties": {
                "name": {"type": "string"},
                "active": {"type": "boolean"},
                "position": {**_VEC3, "description": "contact point in world [m]"},
                "polygon": {"type": "array", "items": _NUM_ARRAY,
                            "description": "contact surface vertices in world [m]"},
                "planned_force": {**_VEC3, "description": "[N], world frame"},
                "measured_force": {**_VEC3, "description": "[N], world frame"},
                "needed_force": {**_VEC3, "description": "a hand's least force balancing "
                                 "the planned instant [N], world frame"},
            },
            "required": ["name", "active", "planned_force", "measured_force"],
        }},
    }, ["contacts"])),
    BALANCE: ("mcwalk.Balance", _object("mcwalk.Balance", {
        "angular_momentum_rate": {**_VEC3, "description": "dL/dt about the CoM [N m]"},
        "angular_momentum_rate_norm": {"type": "number", "description": "[N m]"},
        "oracle_residual": {"type": "number", "description": "balance oracle residual [N]"},
    }, ["angular_momentum_rate", "angular_momentum_rate_norm", "oracle_residual"])),
    STATUS: ("mcwalk.Status", _object("mcwalk.Status", {
        "fell": {"type": "boolean"},
        "reason": {"type": ["string", "null"]},
    }, ["fell", "reason"])),
    SUMMARY: ("mcwalk.Summary", _object("mcwalk.Summary", {}, [])),
}
"""Topic -> (schema name, JSON schema) of every JSON topic."""
