import math

import mujoco
import numpy as np
import pytest

from tasktokens.assets.humanoid import (
    ARMATURE_FACTOR,
    BODY_NAMES,
    STAND_HEIGHT,
    TIMESTEP,
    action_offset_scale,
    hinge_offset_scale,
    humanoid_model,
    humanoid_spec,
    humanoid_xml,
)


@pytest.fixture(scope="module")
def model():
    return humanoid_model()


def test_deepmimic_skeleton_sizes(model):
    assert model.nbody - 1 == len(BODY_NAMES) == 15
    assert [model.body(i).name for i in range(1, model.nbody)] == list(BODY_NAMES)  # the arrays' order
    assert model.nu == 28 and model.nq == 35 and model.nv == 34
    assert sum(model.body_mass) == pytest.approx(45.0)
    assert model.opt.timestep == pytest.approx(1 / 120)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_position_actuators_and_armature(model):
    for a in range(model.nu):
        kp = model.actuator_gainprm[a, 0]
        assert model.actuator_biasprm[a, 1] == pytest.approx(-kp)  # position servo, not a joint spring
        dof = model.jnt_dofadr[model.actuator_trnid[a, 0]]
        assert model.dof_armature[dof] == pytest.approx(ARMATURE_FACTOR * kp * TIMESTEP**2, rel=1e-3)
    assert (model.jnt_stiffness == 0).all()


def test_rest_pose_is_world_aligned_and_standing(model):
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.xquat[1:], np.tile([1, 0, 0, 0], (15, 1)), atol=1e-12)
    assert data.xpos[model.body("pelvis").id][2] == pytest.approx(STAND_HEIGHT)
    lowest = min(data.geom_xpos[model.geom(f).id][2] - model.geom_size[model.geom(f).id][2]
                 for f in ("right_foot", "left_foot"))
    assert 0.0 < lowest < 0.02  # soles just above the floor


def test_left_and_right_are_mirror_images(model):
    for name in BODY_NAMES:
        if name.startswith("left_"):
            right = model.body(name.replace("left_", "right_"))
            left = model.body(name)
            np.testing.assert_allclose(left.pos * [1, -1, 1], right.pos)
            assert left.mass == right.mass


def test_action_scaling_follows_joint_ranges(model):
    offset, scale = action_offset_scale(model)
    for a in range(model.nu):
        j = model.actuator_trnid[a, 0]
        lo, hi = model.jnt_range[j]
        if model.joint(j).name.endswith(("knee", "elbow")):
            assert offset[a] == pytest.approx((lo + hi) / 2) and scale[a] == pytest.approx(0.7 * (hi - lo))
        else:
            assert offset[a] == 0 and scale[a] == pytest.approx(min(1.2 * max(-lo, hi), math.pi))


def test_spec_is_editable_for_task_bodies():
    spec = humanoid_spec()
    box = spec.worldbody.add_body(name="box", pos=[2, 0, 0.9])
    box.add_freejoint()
    box.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.2, 0.2, 0.9], mass=8.6)
    model = spec.compile()
    assert model.nbody == 17 and model.nq == 42
    assert "<mujoco" in humanoid_xml()


def test_actuators_follow_the_joint_order(model):
    """Action i drives the hinge at qpos[7 + i], so actions line up with qpos and the clips."""
    for a in range(model.nu):
        assert model.jnt_qposadr[model.actuator_trnid[a, 0]] == 7 + a


def test_the_arena_is_small_and_ample():
    """2 MB per simulation (MuJoCo's default reserved 16 MB: 8 GB at 512 envs); random flailing uses a few %."""
    model = humanoid_model()
    assert model.narena == 2 * 1024 * 1024
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for _ in range(1200):
        data.ctrl[:] = rng.uniform(-3, 3, model.nu)
        mujoco.mj_step(model, data)
    assert data.maxuse_arena < model.narena / 10


def test_the_action_torque_benchmark_scales_amps_joints_by_our_own_rule(model):
    """benchmarks/action_torque.py compares torque per action unit only if AMP's joints are scaled
    as ours are: by `hinge_offset_scale`, the rule `action_offset_scale` applies to our limits."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "action_torque.py"
    spec = importlib.util.spec_from_file_location("action_torque", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    _, scales = action_offset_scale(model)
    for a in range(model.nu):
        joint = model.actuator_trnid[a, 0]
        assert hinge_offset_scale(model.joint(joint).name, *model.jnt_range[joint])[1] == pytest.approx(scales[a])
    table = bench.torque_table()
    assert table.count("\n") == len(bench.AMP) + 1  # a row for every AMP joint of ours
    # AMP's right hip x: 500 x 1.2 x 100 deg of ours against 300 x 1.2 x 60 deg
    assert f"| right_hip_x | {500 * 1.2 * math.radians(100):.0f} | {300 * 1.2 * math.radians(60):.0f} |" in table
