"""The settings added for the closed-loop walk-hand: off by default, each doing one thing."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mcwalk.controller.scenario import load_run_scenario
from mcwalk.controller.wbik import IkOptions, IkTargets, WholeBodyIk
from mcwalk.errors import InputError
from mcwalk.sim.limb_targets import hand_press_offset
from mcwalk.sim.loop import ClosedLoop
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
    # (stairs-hand sets its own since session 11: the stairs ramp's, per planner.)
    aqp = loop_options_for(load_run_scenario("walk-hand"), "aqp")
    fpp = loop_options_for(load_run_scenario("walk-hand"), "fpp-sca")
    assert aqp.hand_force_target == pytest.approx(50.0)
    assert fpp.hand_force_target == pytest.approx(50.0)
    assert aqp.ik.hand_orientation_cost == pytest.approx(5.0)
    assert fpp.ik.hand_orientation_cost == 0.0
    for options in (aqp, fpp):
        assert options.ik.joint_posture_cost is not None
        assert options.ik.joint_posture_cost["RShoulderYaw"] == pytest.approx(0.2)
        assert options.ik.joint_posture_cost["RHipYaw"] == pytest.approx(5.0)
    for name in ("walk", "jump"):
        for planner in ("aqp", "fpp-sca"):
            options = loop_options_for(load_run_scenario(name), planner)
            assert options.hand_force_target == 0.0
            assert options.ik.joint_posture_cost is None
    # FPP-SCA's own settings (session 8): the press offset capped at 3 cm, the holding
    # horizons from the last landing on, with the real soles; AQP keeps the defaults.
    assert (fpp.hand_force_max_offset, fpp.hold_lead) == (pytest.approx(0.03), 0.7)
    assert fpp.hold_sole_size == pytest.approx((0.283, 0.1045))
    assert (fpp.limbs.xy_end, fpp.limbs.descent_start) == (0.85, 0.8)
    assert (aqp.hand_force_max_offset, aqp.hold_lead, aqp.hold_sole_size) == (0.05, 0.0, None)
    stairs = {p: loop_options_for(load_run_scenario("stairs-hand"), p) for p in ("aqp", "fpp-sca")}
    assert [stairs[p].hand_force_target for p in stairs] == [95.0, 60.0]
    assert [stairs[p].ik.hand_cost_ramp_time for p in stairs] == [0.05, 0.0]


def test_force_feedback_moves_the_hand_target_into_the_wall_during_the_phase() -> None:
    scenario = load_run_scenario("walk-hand")
    loop = ClosedLoop(scenario, "aqp", LoopOptions(hand_force_target=50.0))
    hand = next(c for c in scenario.contact_plan.contacts if c.name == "right_hand")
    normal = hand.phases[0].normal
    plain = loop.limbs.target(hand, 2.0)
    assert plain is not None and plain.in_contact
    # The robot stands at its start, far from the wall: no force on the hand.
    first = loop.limb_targets.at(2.0, False, loop.com)["right_hand"]
    second = loop.limb_targets.at(2.004, False, loop.com)["right_hand"]
    assert first is not None and second is not None
    step = 0.01 * 50.0 * loop.options.ik_period
    np.testing.assert_allclose(first.position, plain.position - step * normal, atol=1e-12)
    np.testing.assert_allclose(second.position, plain.position - 2 * step * normal,
                               atol=1e-12)
    # Outside the phase: the plain target, and the offset starts again from 0.
    after = loop.limb_targets.at(2.7, False, loop.com)["right_hand"]
    expected = loop.limbs.target(hand, 2.7)
    assert after is not None and expected is not None
    np.testing.assert_allclose(after.position, expected.position, atol=1e-12)
    assert "right_hand" not in loop.limb_targets.press_offset


def _hand_near_the_wall(pad: float, gap: float) -> tuple[int, float]:
    """walk-hand's robot with its right hand sphere ``gap`` off the wall's face: the number
    of hand-wall contacts and the hand's normal force after a few physics steps."""
    import dataclasses

    from mcwalk.models import constants as names
    from mcwalk.models import load_model

    scenario = dataclasses.replace(load_run_scenario("walk-hand"), hand_pad=pad)
    model = load_model(scenario, variant=scenario.robot_variant)
    model.opt.gravity[:] = 0.0  # the robot floats, and only its right hand touches anything
    hand = model.geom(names.RIGHT_HAND_GEOM).id
    robot = model.body_rootid[model.geom_bodyid] != 0
    model.geom_contype[robot & (np.arange(model.ngeom) != hand)] = 0
    model.geom_conaffinity[robot & (np.arange(model.ngeom) != hand)] = 0
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.HALF_SITTING).id)
    data.qpos[2] += 0.05
    mujoco.mj_forward(model, data)
    face = -0.55  # the wall's face, y = -0.55 m (closed_loop/walk-hand.toml)
    data.qpos[1] += face + names.HAND_SPHERE_RADIUS + gap - data.geom_xpos[hand][1]
    data.qvel[1] = -0.05  # drifting towards the wall
    mujoco.mj_forward(model, data)
    contacts, normal, force = 0, 0.0, np.zeros(6)
    for i in range(data.ncon):
        if hand in (data.contact[i].geom1, data.contact[i].geom2):
            mujoco.mj_contactForce(model, data, i, force)
            contacts, normal = contacts + 1, normal + force[0]
    return contacts, normal


def test_hand_pad_is_the_hand_geoms_margin_and_bears_load_before_the_rigid_sphere() -> None:
    from mcwalk.models import constants as names
    from mcwalk.models import load_model

    scenario = load_run_scenario("walk-hand")
    assert scenario.hand_pad == pytest.approx(0.03)
    model = load_model(scenario, variant=scenario.robot_variant)
    for geom in names.HAND_GEOMS:
        g = model.geom(geom).id
        assert model.geom_margin[g] == pytest.approx(0.03)
        assert model.geom_solimp[g][:3] == pytest.approx([0.0, 0.95, 0.03])
    walk = load_model(load_run_scenario("walk"))
    assert walk.geom_margin[walk.geom(names.RIGHT_HAND_GEOM).id] == 0.0
    # 2 cm off the wall: a contact that pushes with the pad, none without it.
    with_pad, force = _hand_near_the_wall(0.03, 0.02)
    assert with_pad >= 1 and force > 0.0
    assert _hand_near_the_wall(0.0, 0.02)[0] == 0
    # 4 cm off: beyond the pad.
    assert _hand_near_the_wall(0.03, 0.04)[0] == 0


def test_hand_pad_rejects_a_negative_thickness(tmp_path) -> None:
    from mcwalk.controller.scenario import closed_loop_scenarios, load_scenario
    from mcwalk.errors import ScenarioError

    text = closed_loop_scenarios()["walk-hand"].read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("hand_pad = 0.03", "hand_pad = -0.01"))
    with pytest.raises(ScenarioError, match="hand_pad"):
        load_scenario(bad)


def _mink_rows_as_bounds(g: np.ndarray, h: np.ndarray, nv: int
                         ) -> tuple[np.ndarray, np.ndarray]:
    """``G dq <= h`` whose every row is one +-1 entry, as ``(lower, upper)`` on ``dq``."""
    rows, cols = np.nonzero(g)
    assert np.array_equal(np.bincount(rows, minlength=g.shape[0]), np.ones(g.shape[0]))
    lower, upper = np.full(nv, -np.inf), np.full(nv, np.inf)
    for r, c in zip(rows, cols, strict=True):
        if g[r, c] > 0:
            upper[c] = min(upper[c], h[r] / g[r, c])
        else:
            lower[c] = max(lower[c], h[r] / g[r, c])
    return lower, upper


def _captured_steps(ik: WholeBodyIk, steps: int) -> list:  # type: ignore[type-arg]
    """The IK problems of a few steps towards a CoM 3-4 cm away (limits and targets vary)."""
    import mink

    com = ik.configuration.data.subtree_com[1].copy()
    targets = IkTargets(com=com + np.array([0.03, -0.02, -0.01]))
    out = []
    build = mink.build_ik
    for _step in range(steps):
        captured: list = []  # type: ignore[type-arg]

        def capture(*args, _build=build, _out=captured, **kwargs):  # type: ignore[no-untyped-def]
            problem = _build(*args, **kwargs)
            _out.append((problem, ik.configuration.q.copy()))
            return problem

        mink.build_ik = capture
        try:
            ik.step(ik.configuration.q.copy(), targets, 0.004)
        finally:
            mink.build_ik = build
        out.extend(captured)
    return out


def test_the_step_bounds_are_minks_configuration_and_velocity_limits() -> None:
    import mink

    from mcwalk.models import constants as names

    ik, model = _ik(IkOptions(velocity_limit_scale=3.0))
    scaled = {k: 3.0 * v for k, v in names.VELOCITY_LIMITS.items()}
    limits = [mink.ConfigurationLimit(model), mink.VelocityLimit(model, scaled)]
    checked = 0
    for problem, q in _captured_steps(ik, 5):
        configuration = mink.Configuration(model, q)
        rows = [limit.compute_qp_inequalities(configuration, 0.004) for limit in limits]
        lower, upper = _mink_rows_as_bounds(np.vstack([r.G for r in rows]),
                                            np.concatenate([r.h for r in rows]), model.nv)
        np.testing.assert_array_equal(problem.lb, lower)
        np.testing.assert_array_equal(problem.ub, upper)
        checked += 1
    assert checked == 5
    assert np.isinf(upper[:6]).all() and np.isfinite(upper[6:]).all()  # the base is free


def test_the_bounded_daqp_solve_is_the_solve_with_minks_rows() -> None:
    import ctypes

    import daqp
    import qpsolvers

    from mcwalk.controller.wbik import _solve_qp

    ik, model = _ik(IkOptions())
    solutions: list[np.ndarray] = []
    for problem, _q in _captured_steps(ik, 5):
        assert problem.A is None and problem.G is None  # the direct path is taken
        x = _solve_qp(problem, "daqp")
        # The same limits as mink's rows [I; -I] (the form of mink's limits), solved by DAQP.
        finite = np.isfinite(problem.ub)
        eye = np.eye(model.nv)[finite]
        g = np.vstack([eye, -eye])
        h = np.concatenate([problem.ub[finite], -problem.lb[finite]])
        rows, _, flag, _ = daqp.solve(problem.P, problem.q, g, h, np.full(h.size, -1e30),
                                      np.zeros(h.size, dtype=ctypes.c_int))
        assert flag > 0
        np.testing.assert_allclose(x, rows, rtol=0.0, atol=1e-12)
        # And through qpsolvers, with the bounds as bounds.
        reference = qpsolvers.solve_problem(problem, solver="daqp").x
        np.testing.assert_allclose(x, reference, rtol=0.0, atol=1e-12)
        solutions.append(x)
    assert len(solutions) == 5
    # The steps did differ (a constant problem would compare one solve five times).
    assert not np.array_equal(solutions[0], solutions[-1])


def test_a_limb_target_is_set_again_only_when_it_changes() -> None:
    from mcwalk.controller.limb_motion import LimbTarget
    from mcwalk.models import constants as names

    ik, _ = _ik(IkOptions())
    site = names.SOLE_SITES[0]
    task = ik.limb_tasks[site]
    calls: list[np.ndarray] = []
    original = task.set_target

    def counting(target):  # type: ignore[no-untyped-def]
        calls.append(target.translation().copy())
        original(target)

    task.set_target = counting  # type: ignore[method-assign]
    data = ik.configuration.data
    sid = ik.model.site(site).id
    position = data.site_xpos[sid].copy()
    rotation = data.site_xmat[sid].reshape(3, 3).copy()
    com = data.subtree_com[1].copy()

    def step(p: np.ndarray) -> None:
        limb = LimbTarget(p.copy(), rotation.copy(), True)  # new arrays, as the loop makes
        ik.step(ik.configuration.q.copy(), IkTargets(com=com, limbs={site: limb}), 0.004)

    step(position)
    step(position)  # the same values in new arrays: not set again
    assert len(calls) == 1
    moved = position + np.array([0.01, 0.0, 0.0])
    step(moved)
    assert len(calls) == 2 and np.allclose(calls[-1], moved)


def test_hand_cost_ramp_raises_the_hand_costs_from_zero_and_is_off_by_default() -> None:
    from mcwalk.controller.limb_motion import LimbTarget, smoothstep
    from mcwalk.models import constants as names

    site = names.CONTACT_SITE_OF["right_hand"]
    dt = 0.004

    def costs(options: IkOptions, steps: int) -> list[tuple[float, float]]:
        ik, _ = _ik(options)
        data = ik.configuration.data
        sid = ik.model.site(site).id
        limb = LimbTarget(data.site_xpos[sid] + np.array([0.0, -0.05, 0.05]),
                          data.site_xmat[sid].reshape(3, 3).copy(), False)
        com = data.subtree_com[1].copy()
        task = ik.limb_tasks[site]
        out = []
        for _ in range(steps):
            ik.step(ik.configuration.q.copy(), IkTargets(com=com, limbs={site: limb}), dt)
            out.append((float(task.cost[0]), float(task.cost[4])))
        # the hand loses its target, then gets one again: the ramp starts over
        ik.step(ik.configuration.q.copy(), IkTargets(com=com, limbs={site: None}), dt)
        ik.step(ik.configuration.q.copy(), IkTargets(com=com, limbs={site: limb}), dt)
        out.append((float(task.cost[0]), float(task.cost[4])))
        return out

    plain = costs(IkOptions(hand_orientation_cost=10.0), 3)
    assert all(c == pytest.approx((30.0, 10.0)) for c in plain)  # off: full at once
    ramp_time = 10 * dt
    ramped = costs(IkOptions(hand_orientation_cost=10.0, hand_cost_ramp_time=ramp_time), 12)
    for k, (position, orientation) in enumerate(ramped[:12]):
        s = smoothstep((k + 1) * dt / ramp_time)
        assert position == pytest.approx(30.0 * s) and orientation == pytest.approx(10.0 * s)
    assert ramped[9] == pytest.approx((30.0, 10.0)) and ramped[11] == pytest.approx((30.0, 10.0))
    assert ramped[0][0] < 1.0
    assert ramped[12][0] == pytest.approx(30.0 * smoothstep(dt / ramp_time))


@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf")])
def test_a_negative_or_non_finite_hand_cost_ramp_is_refused(value: float) -> None:
    with pytest.raises(InputError, match="hand_cost_ramp_time"):
        IkOptions(hand_cost_ramp_time=value)
