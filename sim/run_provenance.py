"""What a run log carries so that the log alone is enough to re-run the run.

A run is determined by its scenario file, the planner, the seed and the loop settings; its
model is rebuilt from the scenario by :func:`mcwalk.models.build_scene`. The log holds:

- attachments: ``scenario.toml`` (the file the scenario was read from), ``model.xml`` (the
  MJCF that :func:`~mcwalk.models.build_scene` writes for it, byte for byte) and every mesh
  as ``assets/<path>``, ``<path>`` relative to the MJCF's directory (the MJCF reads its
  meshes from ``assets/`` beside it, so a mesh is ``assets/assets/<file>``; this is the
  convention :func:`mcwalk.sim.replay_video.load_model` follows);
- the ``mcwalk`` metadata record: scenario, planner, seed, horizon, rates, the full
  :class:`~mcwalk.sim.loop_options.LoopOptions` as JSON (``loop_options``), and what
  :func:`mcwalk.sim.log_provenance.provenance` adds (versions, git revision).
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from mcwalk.controller.scenario import Scenario, builtin_scenarios, closed_loop_scenarios
from mcwalk.errors import InputError, LogError
from mcwalk.sim import log_topics as topics
from mcwalk.sim.loop import ClosedLoop
from mcwalk.sim.loop_options import LoopOptions

_BUILTIN = "builtin:"
_CLOSED_LOOP = "closed_loop/"

T = TypeVar("T")


def scenario_file(scenario: Scenario) -> Path:
    """The ``.toml`` file a scenario was loaded from.

    Raises:
        InputError: The scenario did not come from a file (built with ``parse_scenario``
            from a table), so the log could not re-run it.
    """
    source = scenario.source
    if source.startswith(_BUILTIN):
        name = source[len(_BUILTIN):]
        table = builtin_scenarios()
        if name.startswith(_CLOSED_LOOP):
            name, table = name[len(_CLOSED_LOOP):], closed_loop_scenarios()
        if name in table:
            return table[name]
    elif source and Path(source).is_file():
        return Path(source)
    raise InputError(f"scenario '{scenario.name}': source '{source}' is not a file; a run "
                     "log needs the scenario file")


def model_files(scenario: Scenario) -> dict[str, bytes]:
    """``model.xml`` and its ``assets/...`` meshes, as :func:`build_scene` writes them."""
    from mcwalk.models import build_scene

    with tempfile.TemporaryDirectory(prefix="mcwalk-model-") as tmp:
        path = build_scene(scenario, out_dir=tmp, variant=scenario.robot_variant)
        files = {topics.MODEL_ATTACHMENT: path.read_bytes()}
        for asset in sorted(path.parent.rglob("*")):
            if asset.is_file() and asset != path:
                relative = asset.relative_to(path.parent).as_posix()
                files[topics.ASSET_PREFIX + relative] = asset.read_bytes()
    return files


def run_attachments(scenario: Scenario) -> dict[str, bytes]:
    """Every attachment of a run log: scenario file, MJCF, meshes."""
    return {topics.SCENARIO_ATTACHMENT: scenario_file(scenario).read_bytes(),
            **model_files(scenario)}


_DISTURBANCE = "disturbance"


def options_to_json(options: LoopOptions) -> str:
    """The loop settings as JSON (nested dataclasses as objects, sets as sorted lists).

    A disturbance (any object implementing the loop's ``Disturbance`` protocol) is kept as
    its ``repr`` only: it says what was done, but cannot be rebuilt from the log.
    """

    def encode(value: Any) -> Any:
        if isinstance(value, frozenset | set):
            return sorted(value)
        if isinstance(value, tuple):
            return list(value)
        raise TypeError(f"not JSON serializable: {type(value).__name__}")

    disturbance = getattr(options, _DISTURBANCE, None)
    plain = dataclasses.replace(options, disturbance=None) if disturbance else options
    table = dataclasses.asdict(plain)
    if disturbance is not None:
        table[_DISTURBANCE] = {"repr": repr(disturbance)}
    return json.dumps(table, default=encode, sort_keys=True)


def _build(cls: type[T], table: Mapping[str, Any]) -> T:
    """A dataclass from a JSON table, recursing into fields whose default is a dataclass."""
    kwargs: dict[str, Any] = {}
    names = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for key, value in table.items():
        if key not in names:
            raise LogError(f"loop_options: unknown setting '{key}' of {cls.__name__} "
                           f"(this mcwalk has {', '.join(names)})")
        f = names[key]
        default = (f.default_factory() if f.default_factory is not dataclasses.MISSING
                   else f.default)
        if dataclasses.is_dataclass(default) and isinstance(value, Mapping):
            kwargs[key] = _build(type(default), value)
        elif isinstance(default, frozenset):
            kwargs[key] = frozenset(value)
        elif isinstance(default, tuple) and isinstance(value, list):
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    return cls(**kwargs)


def options_from_json(text: str) -> LoopOptions:
    """The inverse of :func:`options_to_json`.

    Raises:
        LogError: Not JSON, or a setting this version of the loop does not have.
    """
    try:
        table = json.loads(text)
    except ValueError as exc:
        raise LogError(f"loop_options is not JSON: {exc}") from exc
    if not isinstance(table, dict):
        raise LogError("loop_options is not a JSON object")
    if table.get(_DISTURBANCE) is not None:
        raise LogError(f"the run had a disturbance ({table[_DISTURBANCE].get('repr')}), "
                       "which cannot be rebuilt from the log")
    return _build(LoopOptions, table)


def run_metadata(loop: ClosedLoop, rates: Mapping[str, float]) -> dict[str, str]:
    """The ``mcwalk`` metadata record of a run (strings; see the module docstring).

    Args:
        loop: The loop about to run.
        rates: Recorded rate of each topic family, in [Hz].
    """
    o = loop.options
    record = {
        "scenario": loop.scenario.name,
        "scenario_source": loop.scenario.source,
        "planner": loop.planner_name,
        "seed": str(loop.seed),
        "horizon": str(o.horizon_steps),
        "dt": repr(loop.scenario.dt),
        "duration": repr(loop.scenario.duration),
        "physics_timestep": repr(float(loop.model.opt.timestep)),
        "ik_rate_hz": repr(1.0 / o.ik_period),
        "mpc_rate_hz": repr(1.0 / loop.scenario.dt),
        "robot_variant": loop.variant.name,
        "loop_options": options_to_json(o),
    }
    record.update({f"rate_hz.{name}": repr(float(hz)) for name, hz in rates.items()})
    disturbance = loop.options.disturbance
    if disturbance is not None and hasattr(disturbance, "as_metadata"):
        record.update(disturbance.as_metadata())
    return record
