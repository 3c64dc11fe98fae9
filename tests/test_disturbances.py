"""Disturbances (issue 7): parsing, and that each one really changes the run it is given."""

from __future__ import annotations

import argparse
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from mcwalk.controller.scenario import load_run_scenario
from mcwalk.errors import InputError
from mcwalk.models.constants import FOOT_GEOMS, PELVIS_BODY
from mcwalk.sim.disturbances import (
    Disturbances,
    Push,
    parse_com_noise,
    parse_direction,
    parse_push,
    parse_vector,
)
from mcwalk.sim.gait_phases import gait_phases, push_moments
from mcwalk.sim.loop import ClosedLoop
from mcwalk.sim.loop_options import LoopOptions
from mcwalk.sim.sweep_cli import add_disturbance_arguments, disturbance_from_args

WALK = Path(__file__).parents[1] / "controller" / "scenarios" / "closed_loop" / "walk.toml"


def stand_scenario(directory: Path) -> Path:
    """The closed-loop walk cut to its first double support: 0.6 s of standing."""
    text = WALK.read_text()
    head, _, _ = text.partition("[[contacts]]")
    head = head.replace("duration = 4.5", "duration = 0.6").replace(
        "final_position = [0.4, 0.0, 0.665]", "final_position = [0.0, 0.0, 0.665]")
    head = head.replace('name = "walk"', 'name = "stand"')
    feet = "".join(
        f'[[contacts]]\nname = "{name}"\nkind = "rectangle"\nsize = [0.10, 0.03]\nmu = 0.8\n'
        f"phases = [{{ start = 0.0, end = 0.6, position = [0.0, {y}, 0.0] }}]\n\n"
        for name, y in (("left_foot", 0.1033), ("right_foot", -0.1033)))
    path = directory / "stand.toml"
    path.write_text(head + feet + '[planner.aqp]\nnum_qps = 10\n')
    return path


@pytest.fixture(scope="module")
def stand(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return stand_scenario(tmp_path_factory.mktemp("stand"))


# ----------------------------------------------------------------------------- parsing


def test_parse_push_reads_every_field_and_defaults() -> None:
    p = parse_push("t=1.5,impulse=15,dir=lateral")
    assert (p.time_s, p.impulse_ns, p.direction, p.body, p.duration_s) == (
        1.5, 15.0, (0.0, 1.0, 0.0), PELVIS_BODY, 0.1)
    assert p.force_n == pytest.approx(150.0)
    q = parse_push("t=0,impulse=2,dir=3;4;0,body=torso,duration=0.05")
    assert q.direction == pytest.approx((0.6, 0.8, 0.0))
    assert (q.body, q.duration_s) == ("torso", 0.05)
    assert parse_push(q.to_text()) == q


@pytest.mark.parametrize("text,needle", [
    ("t=1,dir=lateral", "missing 'impulse='"),
    ("t=1,impulse=5,dir=lateral,speed=2", "unknown field 'speed'"),
    ("t=1,impulse=5,impulse=6,dir=lateral", "given twice"),
    ("t=1,impulse=five,dir=lateral", "--push impulse: 'five' is not a number"),
    ("t=-1,impulse=5,dir=lateral", "--push t"),
    ("t=1,impulse=5,dir=up", "unknown direction 'up'. Available directions: lateral"),
    ("t=1,impulse=5,dir=0;0;0", "is zero"),
    ("t=1,impulse=5,dir=lateral,duration=0", "--push duration"),
    ("t=1,impulse,dir=lateral", "is not KEY=VALUE"),
])
def test_parse_push_errors_name_the_argument(text: str, needle: str) -> None:
    with pytest.raises(InputError, match="--push") as info:
        parse_push(text)
    assert needle in str(info.value)


def test_vector_noise_and_direction_errors() -> None:
    assert parse_vector("0.01;-0.02;0", "--com-offset") == (0.01, -0.02, 0.0)
    with pytest.raises(InputError, match="--com-offset: '1;2' must be 3 numbers"):
        parse_vector("1;2", "--com-offset")
    assert parse_com_noise("0.001;0.01") == (0.001, 0.01)
    with pytest.raises(InputError, match="--com-noise"):
        parse_com_noise("-1;0")
    assert parse_direction("backward") == (-1.0, 0.0, 0.0)
    for bad in (dict(mass_scale=0.0), dict(friction=-0.1), dict(delay_ticks=-1)):
        with pytest.raises(InputError):
            Disturbances(**bad)  # type: ignore[arg-type]


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_disturbance_arguments(parser)
    return parser.parse_args(list(argv))


def test_disturbance_from_args() -> None:
    assert disturbance_from_args(_args()) is None
    d = disturbance_from_args(_args(
        "--push", "t=1,impulse=5,dir=forward", "--push", "t=2,impulse=3,dir=-lateral",
        "--mass-scale", "1.1", "--com-offset", "0.02;0;0", "--friction", "0.5",
        "--com-noise", "0.001;0.01", "--delay", "2"))
    assert d is not None
    assert [p.direction_name for p in d.pushes] == ["forward", "-lateral"]
    assert (d.mass_scale, d.com_offset_m, d.friction, d.com_noise, d.delay_ticks) == (
        1.1, (0.02, 0.0, 0.0), 0.5, (0.001, 0.01), 2)
    meta = d.as_metadata()
    assert all(isinstance(v, str) for v in meta.values())
    assert meta["disturbance.push.1"].startswith("t=2,impulse=3,dir=-lateral")
    assert Disturbances.from_metadata(meta) == d
    for argv, needle in ((("--delay", "1.5"), "--delay"), (("--mass-scale", "0"), "--mass-s"),
                         (("--friction", "x"), "--friction")):
        with pytest.raises(InputError, match=needle):
            disturbance_from_args(_args(*argv))


def test_gait_phases_of_the_walk() -> None:
    plan = load_run_scenario("walk").contact_plan
    labels = [(p.label, p.start, p.end) for p in gait_phases(plan)]
    assert labels == [("ds1", 0.0, 0.6), ("ss1", 0.6, 1.2), ("ds2", 1.2, 1.9),
                      ("ss2", 1.9, 2.5), ("ds3", 2.5, 3.2), ("ss3", 3.2, 3.8),
                      ("ds4", 3.8, 4.5)]
    times = [m.time_s for m in push_moments(plan, ("ss2",))]
    assert times == pytest.approx([2.05, 2.2, 2.35])
    assert len(push_moments(plan, ("ds",), (0.5,))) == 4
    with pytest.raises(InputError, match="Available phases: ds1, ss1"):
        push_moments(plan, ("ss9",))


# ----------------------------------------------------------------------------- effects


def test_push_impulse_is_exact_off_the_step_grid() -> None:
    push = Push(time_s=0.1013, impulse_ns=7.0, direction=(1.0, 0.0, 0.0),
                direction_name="forward", duration_s=0.05)
    dt = 0.002
    total = sum(push.impulse_in_step(k * dt, dt) for k in range(200))
    assert total == pytest.approx(7.0, rel=1e-9)


def _fake_loop(seed: int) -> Any:
    return SimpleNamespace(rng=np.random.default_rng(seed), t=0.0)


def _measure(d: Disturbances, seed: int, n: int = 5) -> np.ndarray:
    loop = _fake_loop(seed)
    out = []
    for k in range(n):
        loop.t = 0.004 * k
        com, vel = d.corrupt(loop, np.full(3, float(k)), np.zeros(3))
        out.append(np.concatenate([com, vel]))
    return np.array(out)


def test_noise_is_reproducible_with_the_seed_and_offset_is_added() -> None:
    d = Disturbances(com_noise=(0.001, 0.01), com_offset_m=(0.02, 0.0, 0.0))
    a, b, c = _measure(d, 3), _measure(d, 3), _measure(d, 4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    clean = np.array([[k + 0.02, k, k] for k in range(5)])
    assert np.abs(a[:, :3] - clean).max() < 0.01  # noise of 1 mm std
    assert 0.0 < np.abs(a[:, 3:]).std() < 0.05


def test_delay_returns_the_measurement_of_n_ticks_before() -> None:
    out = _measure(Disturbances(delay_ticks=2), 0, n=6)
    np.testing.assert_array_equal(out[:, 0], [0, 0, 0, 1, 2, 3])


@pytest.fixture(scope="module")
def configured(stand: Path) -> tuple[ClosedLoop, ClosedLoop]:
    scenario = load_run_scenario(stand)
    plain = ClosedLoop(scenario, "aqp")
    changed = ClosedLoop(scenario, "aqp", LoopOptions(
        disturbance=Disturbances(mass_scale=1.1, friction=0.5)))
    return plain, changed


def test_mass_scale_changes_the_controllers_mass_only(
        configured: tuple[ClosedLoop, ClosedLoop]) -> None:
    plain, changed = configured
    assert changed.mass == pytest.approx(1.1 * plain.mass)
    assert changed.mpc.mass == pytest.approx(1.1 * plain.mass)
    np.testing.assert_array_equal(changed.model.body_mass, plain.model.body_mass)


def test_friction_changes_the_floor_and_the_feet(
        configured: tuple[ClosedLoop, ClosedLoop]) -> None:
    plain, changed = configured
    for name in ("floor",) + FOOT_GEOMS:
        g = plain.model.geom(name).id
        assert plain.model.geom_friction[g, 0] == pytest.approx(1.0)
        assert changed.model.geom_friction[g, 0] == pytest.approx(0.5)


def test_an_unknown_body_is_an_input_error(stand: Path) -> None:
    d = Disturbances(pushes=(parse_push("t=0.1,impulse=1,dir=forward,body=tail"),))
    with pytest.raises(InputError, match="--push body: unknown body 'tail'. Available bodies"):
        ClosedLoop(load_run_scenario(stand), "aqp", LoopOptions(disturbance=d))


class _ComTrace:
    def __init__(self) -> None:
        self.com: list[np.ndarray] = []
        self.force: list[float] = []

    def on_physics(self, loop: ClosedLoop) -> None:
        self.com.append(loop.com_true.copy())
        self.force.append(float(loop.data.xfrc_applied[1, 1]))

    def on_mpc(self, loop: ClosedLoop, update: Any) -> None:
        pass


def _trace(stand: Path, d: Disturbances | None) -> tuple[dict[str, Any], _ComTrace]:
    trace = _ComTrace()
    loop = ClosedLoop(load_run_scenario(stand), "aqp",
                      LoopOptions(settle_time=0.2, disturbance=d))
    return loop.run(observer=trace), trace


def test_a_push_moves_the_com_and_then_stops(stand: Path) -> None:
    _, calm = _trace(stand, None)
    d = Disturbances(pushes=(parse_push("t=0.1,impulse=6,dir=lateral"),))
    summary, pushed = _trace(stand, d)
    assert not summary["fell"]
    y_calm, y_pushed = np.array(calm.com)[:, 1], np.array(pushed.com)[:, 1]
    before = int(0.1 / 0.004)
    np.testing.assert_allclose(y_pushed[:before], y_calm[:before], atol=1e-9)
    # 6 N s on 40 kg is 0.15 m/s if the CoM were free; the stiff legs on a 21 cm wide
    # stance take most of it through the feet: measured, 2 mm of sway.
    assert (y_pushed - y_calm).max() > 1e-3
    # The force is on during the push only (sampled after each IK tick).
    assert max(pushed.force) > 0.0 and pushed.force[-1] == 0.0
