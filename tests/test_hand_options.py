"""The settings added for the closed-loop walk-hand: off by default, each doing one thing."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mcwalk.controller.scenario import load_run_scenario
from mcwalk.controller.wbik import IkOptions, WholeBodyIk
from mcwalk.errors import InputError
from mcwalk.sim.loop import ClosedLoop, hand_press_offset
from mcwalk.sim.loop_options import LoopOptions, loop_options_for


def test_hand_press_offset_integrates_the_force_error_within_its_bound() -> None:
    # No force: the offset grows into the surface at gain * target.
    assert hand_press_offset(0.0, 0.0, 50.0, 0.01, 0.004, 0.05) == pytest.approx(0.002)
    # Too much force: it backs off; on target: unchanged.
    assert hand_press_offset(0.01, 80.0, 50.0, 0.01, 0.004, 0.05) == pytest.approx(0.0088)
    assert hand_press_offset(0.01, 50.0, 50.0, 0.01, 0.004, 0.05) == pytest.approx(0.01)
    # Bounded either way.
    assert hand_press_offset(0.0499, 0.0, 50.0, 0.01, 0.004, 0.05) == pytest.approx(0.05)
    assert hand_press_offset(-0.0499, 500.0, 50.0, 0.01, 0.004, 0.05) == pytest.approx(-0.05)


def _ik(options: IkOptions) -> tuple[WholeBodyIk, mujoco.MjModel]:
    from mcwalk.models import constants as names
    from mcwalk.models import load_model

    scenario = load_run_scenario("walk-hand")
    model = load_model(scenario, variant=scenario.robot_variant)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.HALF_SITTING).id)
    ik = WholeBodyIk(model, data.qpos.copy(), names.CONTACT_SITES, names.TORSO_BODY,
                     names.LEGS, names.VELOCITY_LIMITS, options)
    return ik, model


def test_joint_posture_cost_sets_the_named_joints_only() -> None:
    plain, model = _ik(IkOptions())
    named, _ = _ik(IkOptions(joint_posture_cost={"RElbowRoll": 0.2, "LHipYaw": 5.0}))
    dof = {n: int(model.jnt_dofadr[model.joint(n).id]) for n in ("RElbowRoll", "LHipYaw")}
    assert plain.posture_task.cost[dof["RElbowRoll"]] == pytest.approx(2.0)
    assert plain.posture_task.cost[dof["LHipYaw"]] == pytest.approx(0.05)
    assert named.posture_task.cost[dof["RElbowRoll"]] == pytest.approx(0.2)
    assert named.posture_task.cost[dof["LHipYaw"]] == pytest.approx(5.0)
    others = np.ones(model.nv, dtype=bool)
    others[list(dof.values())] = False
    np.testing.assert_array_equal(named.posture_task.cost[others],
                                  plain.posture_task.cost[others])


def test_joint_posture_cost_rejects_an_unknown_joint() -> None:
    with pytest.raises(InputError, match="NoSuchJoint"):
        _ik(IkOptions(joint_posture_cost={"NoSuchJoint": 1.0}))


def test_walk_hand_sets_the_hand_options_per_planner_and_walk_keeps_the_defaults() -> None:
    aqp = loop_options_for(load_run_scenario("walk-hand"), "aqp")
    fpp = loop_options_for(load_run_scenario("walk-hand"), "fpp-sca")
    assert aqp.hand_force_target == pytest.approx(50.0)
    assert aqp.ik.hand_orientation_cost == pytest.approx(5.0)
    assert fpp.hand_force_target == 0.0 and fpp.ik.hand_orientation_cost == 0.0
    for options in (aqp, fpp):
        assert options.ik.joint_posture_cost is not None
        assert options.ik.joint_posture_cost["RShoulderYaw"] == pytest.approx(0.2)
        assert options.ik.joint_posture_cost["RHipYaw"] == pytest.approx(5.0)
    for name in ("walk", "jump", "stairs-hand"):
        for planner in ("aqp", "fpp-sca"):
            options = loop_options_for(load_run_scenario(name), planner)
            assert options.hand_force_target == 0.0
            assert options.ik.joint_posture_cost is None


def test_force_feedback_moves_the_hand_target_into_the_wall_during_the_phase() -> None:
    scenario = load_run_scenario("walk-hand")
    loop = ClosedLoop(scenario, "aqp", LoopOptions(hand_force_target=50.0))
    hand = next(c for c in scenario.contact_plan.contacts if c.name == "right_hand")
    normal = hand.phases[0].normal
    plain = loop.limbs.target(hand, 2.0)
    assert plain is not None and plain.in_contact
    # The robot stands at its start, far from the wall: no force on the hand.
    first = loop._limb_targets(2.0, in_flight=False)["right_hand"]
    second = loop._limb_targets(2.004, in_flight=False)["right_hand"]
    assert first is not None and second is not None
    step = 0.01 * 50.0 * loop.options.ik_period
    np.testing.assert_allclose(first.position, plain.position - step * normal, atol=1e-12)
    np.testing.assert_allclose(second.position, plain.position - 2 * step * normal,
                               atol=1e-12)
    # Outside the phase: the plain target, and the offset starts again from 0.
    after = loop._limb_targets(2.7, in_flight=False)["right_hand"]
    expected = loop.limbs.target(hand, 2.7)
    assert after is not None and expected is not None
    np.testing.assert_allclose(after.position, expected.position, atol=1e-12)
    assert "right_hand" not in loop._press_offset
