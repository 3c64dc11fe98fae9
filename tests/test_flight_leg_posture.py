"""``flight_leg_posture_cost``: the legs' posture cost in flight and just after the landing."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mcwalk.controller.scenario import load_run_scenario
from mcwalk.controller.wbik import IkOptions, IkTargets, WholeBodyIk
from mcwalk.sim.flight_phases import FlightPhases
from mcwalk.sim.loop_options import LoopOptions, loop_options_for


def _ik() -> tuple[WholeBodyIk, mujoco.MjModel, np.ndarray]:
    from mcwalk.models import constants as names
    from mcwalk.models import load_model

    scenario = load_run_scenario("jump")
    model = load_model(scenario, variant=scenario.robot_variant)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.HALF_SITTING).id)
    ik = WholeBodyIk(model, data.qpos.copy(), names.CONTACT_SITES, names.TORSO_BODY,
                     names.LEGS, names.VELOCITY_LIMITS, IkOptions())
    legs = np.zeros(model.nv, dtype=bool)
    legs[[model.jnt_dofadr[model.joint(j).id] for j in names.LEGS]] = True
    return ik, data.qpos.copy(), legs


def test_leg_posture_cost_sets_the_leg_joints_for_that_step_only() -> None:
    ik, qpos, legs = _ik()
    plain = ik.posture_task.cost.copy()
    com = ik.configuration.data.subtree_com[1].copy()
    ik.step(qpos, IkTargets(com=com, leg_posture_cost=5.0), 0.004)
    np.testing.assert_allclose(ik.posture_task.cost[legs], 5.0)
    np.testing.assert_array_equal(ik.posture_task.cost[~legs], plain[~legs])
    ik.step(qpos, IkTargets(com=com), 0.004)  # back to the options' costs
    np.testing.assert_array_equal(ik.posture_task.cost, plain)


def _flights(options: LoopOptions, touchdown: float | None) -> FlightPhases:
    flights = FlightPhases([(2.0, 2.26)], 0.1, options)
    flights.touchdown = None if touchdown is None else (touchdown, 0.6, -1.5)
    return flights


@pytest.mark.parametrize("mode,t,touchdown,expected", [
    ("flight", 2.1, None, 5.0),      # in flight
    ("landing", 2.3, 2.26, 5.0),     # 40 ms after the touchdown
    (None, 2.6, 2.26, None),         # 0.34 s after it: the options' costs again
    (None, 1.5, None, None),         # before the take-off
])
def test_flight_leg_posture_in_flight_and_just_after_the_touchdown(
        mode: str | None, t: float, touchdown: float | None, expected: float | None) -> None:
    options = LoopOptions(flight_leg_posture_cost=5.0, flight_leg_posture_time=0.3)
    got = _flights(options, touchdown).leg_posture(t, mode)
    assert got == expected


def test_flight_leg_posture_is_off_by_default_and_in_the_walk() -> None:
    assert LoopOptions().flight_leg_posture_cost is None
    assert loop_options_for(load_run_scenario("walk"), "aqp").flight_leg_posture_cost is None
    got = _flights(LoopOptions(), 2.0).leg_posture(2.1, "flight")
    assert got is None
