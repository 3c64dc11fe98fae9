"""The Romeo model: generation, scenes, the Pinocchio twin, standing, reproducibility."""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from mcwalk.controller.scenario import builtin_scenarios, load_scenario
from mcwalk.errors import ModelError, UnknownNameError
from mcwalk.models import constants as c
from mcwalk.models.cache import cache_root, ensure_robot, generate
from mcwalk.models.scene import build_scene, cli_build, load_model
from mcwalk.models.source import romeo_source
from mcwalk.models.twin import (
    PinocchioTwin,
    q_from_mujoco,
    qpos_from_pinocchio,
    qvel_from_pinocchio,
    v_from_mujoco,
)
from mcwalk.models.urdf import read_urdf
from mcwalk.models.variants import VARIANTS, ActuatorVariant, get_variant

TOL = 1e-9


@pytest.fixture(scope="module", autouse=True)
def private_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Every test of this module builds into a fresh cache, not the user's."""
    old = os.environ.get("MCWALK_CACHE")
    os.environ["MCWALK_CACHE"] = str(tmp_path_factory.mktemp("mcwalk_cache"))
    yield cache_root()
    if old is None:
        del os.environ["MCWALK_CACHE"]
    else:
        os.environ["MCWALK_CACHE"] = old


@pytest.fixture(scope="module")
def robot_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ensure_robot().mjcf()))


@pytest.fixture(scope="module")
def twin() -> PinocchioTwin:
    return PinocchioTwin(ensure_robot().mjcf())


def test_cache_lives_under_mcwalk_cache(private_cache: Path) -> None:
    files = ensure_robot()
    assert files.directory.parent == private_cache
    assert private_cache.name == "models"
    assert files.directory.name == files.content_hash
    assert all(files.mjcf(v).is_file() for v in VARIANTS)


@pytest.mark.parametrize("name", list(builtin_scenarios()))
def test_scene_loads_for_every_builtin(name: str, tmp_path: Path) -> None:
    scenario = load_scenario(name)
    path = cli_build(name, tmp_path)
    assert path == tmp_path / "scene.xml"
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.body(1).name == c.ROOT_BODY
    assert model.nu == len(c.JOINT_NAMES) and model.nq == 7 + len(c.JOINT_NAMES)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert 0.001 <= model.opt.timestep <= 0.002
    for box in scenario.terrain:
        geom = model.geom(box.name)
        np.testing.assert_allclose(geom.size, box.size / 2.0)
        np.testing.assert_allclose(geom.pos, box.center)
    # The keyframe stands the robot on the scenario's initial feet.
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(c.HALF_SITTING).id)
    mujoco.mj_forward(model, data)
    soles = np.mean([data.site(s).xpos for s in c.SOLE_SITES], axis=0)
    feet = np.mean([ct.phases[0].position for ct in scenario.contact_plan.contacts
                    if ct.name in ("left_foot", "right_foot")], axis=0)
    np.testing.assert_allclose(soles, feet, atol=1e-12)


def test_load_model_by_name_matches_scene_file() -> None:
    model = load_model("walk-hand")
    assert model.geom("wall").size[1] == pytest.approx(0.05)
    assert model.body(1).name == c.ROOT_BODY


def test_total_mass_equals_urdf(robot_model: mujoco.MjModel, twin: PinocchioTwin) -> None:
    # With a free flyer on the URDF root, so that the pelvis ``body`` (fixed to the root by
    # ``waist``) is not merged into the universe and lost from the total.
    urdf_model = pin.buildModelFromUrdf(str(romeo_source().urdf), pin.JointModelFreeFlyer())
    urdf_mass = pin.computeTotalMass(urdf_model)
    assert urdf_mass == pytest.approx(40.53, abs=0.01)
    assert robot_model.body_subtreemass[1] == pytest.approx(urdf_mass, abs=1e-3)
    assert twin.total_mass == pytest.approx(urdf_mass, abs=1e-3)


def test_constants_match_urdf(robot_model: mujoco.MjModel) -> None:
    urdf = read_urdf(romeo_source().urdf)
    revolute = {j.name: j for j in urdf.joints if j.type == "revolute"}
    assert set(revolute) == set(c.JOINT_NAMES) and len(c.JOINT_NAMES) == 31
    for name in c.JOINT_NAMES:
        assert c.VELOCITY_LIMITS[name] == revolute[name].velocity
        assert c.EFFORT_LIMITS[name] == revolute[name].effort
        np.testing.assert_allclose(robot_model.joint(name).range,
                                   (revolute[name].lower, revolute[name].upper))
    assert [robot_model.joint(i).name for i in range(1, robot_model.njnt)] == list(c.JOINT_NAMES)
    assert [robot_model.actuator(i).name for i in range(robot_model.nu)] == list(c.JOINT_NAMES)
    for site in (*c.CONTACT_SITES, "l_sole", "r_gripper"):
        robot_model.site(site)  # raises KeyError when missing


def _random_state(model: mujoco.MjModel, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    qpos = np.zeros(model.nq)
    qpos[:3] = rng.uniform(-1.0, 1.0, 3)
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    qpos[7:] = rng.uniform(model.jnt_range[1:, 0], model.jnt_range[1:, 1])
    return qpos, rng.normal(size=model.nv)


def _mujoco_centroidal(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, ...]:
    """CoM, CoM velocity and angular momentum about the CoM, summed body by body."""
    mass = model.body_mass[1:]
    com = mass @ data.xipos[1:] / mass.sum()
    velocity = np.zeros(6)
    linear, angular = np.zeros(3), np.zeros(3)
    for body in range(1, model.nbody):
        # [angular; linear] velocity at the body's CoM, world orientation.
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, body, velocity, 0)
        rotation = data.ximat[body].reshape(3, 3)
        inertia = rotation @ np.diag(model.body_inertia[body]) @ rotation.T
        linear += model.body_mass[body] * velocity[3:]
        angular += inertia @ velocity[:3]
        angular += model.body_mass[body] * np.cross(data.xipos[body] - com, velocity[3:])
    return com, linear / mass.sum(), angular


def test_twin_agrees_with_mujoco_at_random_states(robot_model: mujoco.MjModel,
                                                  twin: PinocchioTwin) -> None:
    data = mujoco.MjData(robot_model)
    rng = np.random.default_rng(4)
    assert twin.total_mass == pytest.approx(robot_model.body_subtreemass[1], abs=TOL)
    for _ in range(50):
        qpos, qvel = _random_state(robot_model, rng)
        data.qpos[:], data.qvel[:] = qpos, qvel
        mujoco.mj_forward(robot_model, data)
        mujoco.mj_subtreeVel(robot_model, data)
        com, com_velocity, angular = _mujoco_centroidal(robot_model, data)
        state = twin.from_mujoco_state(qpos, qvel)
        np.testing.assert_allclose(state.position_com_in_world, com, atol=TOL)
        np.testing.assert_allclose(state.position_com_in_world, data.subtree_com[1], atol=TOL)
        np.testing.assert_allclose(state.velocity_com_in_world, com_velocity, atol=TOL)
        np.testing.assert_allclose(state.linear_momentum_in_world,
                                   twin.total_mass * com_velocity, atol=TOL)
        np.testing.assert_allclose(state.angular_momentum_about_com_in_world, angular, atol=TOL)
        np.testing.assert_allclose(state.angular_momentum_about_com_in_world,
                                   data.subtree_angmom[1], atol=TOL)
        q = q_from_mujoco(qpos)
        np.testing.assert_allclose(twin.com(q), com, atol=TOL)
        np.testing.assert_allclose(twin.com_velocity(q, v_from_mujoco(qpos, qvel)),
                                   com_velocity, atol=TOL)
        for name, placement in twin.site_placements(q).items():
            np.testing.assert_allclose(placement.translation, data.site(name).xpos, atol=TOL)
            np.testing.assert_allclose(placement.rotation,
                                       data.site(name).xmat.reshape(3, 3), atol=TOL)


def test_twin_fast_paths_equal_their_numpy_statements_bit_for_bit(
        robot_model: mujoco.MjModel, twin: PinocchioTwin) -> None:
    from mcwalk.models.twin import _rotation_root_to_world

    def numpy_rotation(qpos: np.ndarray) -> np.ndarray:  # the statement before the speed-up
        w, x, y, z = qpos[3:7] / np.linalg.norm(qpos[3:7])
        return np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])

    rng = np.random.default_rng(7)
    for _ in range(200):
        qpos, qvel = _random_state(robot_model, rng)
        qpos[3:7] *= rng.uniform(0.9, 1.1)  # not quite unit, as after an integration
        np.testing.assert_array_equal(_rotation_root_to_world(qpos), numpy_rotation(qpos))
        fast = twin.from_mujoco_state(qpos, qvel)
        v_numpy = np.concatenate([numpy_rotation(qpos).T @ qvel[0:3], qvel[3:]])
        slow = twin.centroidal_state(q_from_mujoco(qpos), v_numpy)
        for field in ("position_com_in_world", "velocity_com_in_world",
                      "linear_momentum_in_world", "angular_momentum_about_com_in_world"):
            np.testing.assert_array_equal(getattr(fast, field), getattr(slow, field))


def test_state_conversions_round_trip(robot_model: mujoco.MjModel) -> None:
    qpos, qvel = _random_state(robot_model, np.random.default_rng(1))
    q = q_from_mujoco(qpos)
    assert q[6] == qpos[3] and tuple(q[3:6]) == tuple(qpos[4:7])  # w last in Pinocchio
    np.testing.assert_allclose(qpos_from_pinocchio(q), qpos)
    np.testing.assert_allclose(qvel_from_pinocchio(q, v_from_mujoco(qpos, qvel)), qvel)


def test_standing_half_sitting_for_10_s() -> None:
    model = load_model("walk")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(c.HALF_SITTING).id)
    mujoco.mj_forward(model, data)
    com0 = data.subtree_com[1].copy()
    floor = model.geom(c.FLOOR_GEOM).id
    allowed = {model.geom(g).id for g in c.FOOT_GEOMS}
    touching: set[str] = set()
    drift = 0.0
    for _ in range(int(round(10.0 / model.opt.timestep))):
        mujoco.mj_step(model, data)
        drift = max(drift, float(np.linalg.norm(data.subtree_com[1] - com0)))
        for contact in data.contact[: data.ncon]:
            pair = {int(contact.geom1), int(contact.geom2)}
            if floor in pair:
                other = (pair - {floor}).pop()
                if other not in allowed:
                    touching.add(model.geom(other).name)
    assert drift < 0.01, f"CoM drifted {drift:.4f} m"
    assert not touching, f"bodies other than the feet touch the floor: {touching}"
    assert data.qpos[2] > 0.8  # still standing, pelvis near its nominal 0.84 m


def test_build_twice_gives_identical_files(tmp_path: Path) -> None:
    source = romeo_source()
    first, second = tmp_path / "a", tmp_path / "b"
    for directory in (first, second):
        directory.mkdir()
        generate(directory, source)
    files = sorted(p.relative_to(first) for p in first.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(second) for p in second.rglob("*") if p.is_file())
    for rel in files:
        assert (first / rel).read_bytes() == (second / rel).read_bytes(), rel
    scenario = load_scenario("stairs-hand")
    assert (build_scene(scenario, tmp_path / "s1").read_bytes()
            == build_scene(scenario, tmp_path / "s2").read_bytes())


def test_stale_cache_is_rebuilt() -> None:
    files = ensure_robot()
    files.mjcf().unlink()
    (files.directory / "manifest.json").unlink()
    assert ensure_robot().mjcf().is_file()


def test_unknown_variant_lists_the_choices() -> None:
    with pytest.raises(UnknownNameError) as info:
        get_variant("hulk")
    assert info.value.choices == tuple(sorted(VARIANTS))
    assert "default" in str(info.value) and "strong" in str(info.value)
    scenario = replace(load_scenario("walk"), robot_variant="hulk")
    with pytest.raises(UnknownNameError):
        build_scene(scenario)


def test_variant_rejects_bad_groups_and_scales() -> None:
    with pytest.raises(UnknownNameError):
        ActuatorVariant("x", "", {"tentacles": 2.0})
    with pytest.raises(ModelError):
        ActuatorVariant("x", "", {"knees": 0.0})


def test_variant_scales_actuator_and_joint_force_ranges() -> None:
    default = load_model("walk", variant="default")
    strong = load_model("walk", variant="strong")
    jump = load_model("walk", variant="jump")
    for name in c.JOINT_NAMES:
        effort = c.EFFORT_LIMITS[name]
        np.testing.assert_allclose(default.actuator(name).forcerange, (-effort, effort))
        np.testing.assert_allclose(default.jnt_actfrcrange[default.joint(name).id],
                                   (-effort, effort))
        scale = get_variant("strong").scale(name)
        np.testing.assert_allclose(strong.actuator(name).forcerange, (-effort * scale,
                                                                      effort * scale))
        np.testing.assert_allclose(strong.jnt_actfrcrange[strong.joint(name).id], (-effort * scale,
                                                                    effort * scale))
        expected = 3.0 if name in c.LEGS else 1.0
        np.testing.assert_allclose(jump.jnt_actfrcrange[jump.joint(name).id][1], effort * expected)
    assert get_variant("strong").scale("LKneePitch") == 2.0
    assert get_variant("strong").scale("LAnklePitch") == 1.5
