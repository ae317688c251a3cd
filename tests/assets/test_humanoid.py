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
    # AMP's right hip x: 300 x 1.2 x 60 deg against 500 x 1.2 x 100 deg of ours (deepmimic)
    assert f"| right_hip_x | {300 * 1.2 * math.radians(60):.0f} | {500 * 1.2 * math.radians(100):.0f} |" in table


def test_actuations_are_named_and_an_unknown_one_is_refused():
    from tasktokens.assets.humanoid import ACTUATIONS, DEFAULT_ACTUATION, get_actuation
    from tasktokens.names import ACTUATION_NAMES

    assert tuple(ACTUATIONS) == ACTUATION_NAMES and DEFAULT_ACTUATION == "deepmimic"
    with pytest.raises(ValueError, match="unknown actuation 'soft'.*amp.*deepmimic"):
        get_actuation("soft")
    with pytest.raises(ValueError, match="unknown actuation"):
        humanoid_xml(actuation="soft")


def test_the_default_actuation_is_deepmimics_gains_on_the_joint_ranges(model):
    """Every shipped checkpoint was trained on it: hips and knees 500, ankles and shoulders 400,
    torque limits half the gain, the action scale from the joints' own ranges."""
    gains = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[a, 0]): model.actuator_gainprm[a, 0]
             for a in range(model.nu)}
    assert gains["right_hip_x"] == gains["left_knee"] == 500 and gains["left_ankle_z"] == gains["right_shoulder_y"] == 400
    assert gains["abdomen_x"] == 1000 and gains["neck_z"] == 100 and gains["right_elbow"] == 300
    np.testing.assert_allclose(model.actuator_forcerange[:, 1], model.actuator_gainprm[:, 0] / 2)


def test_the_amp_actuation_softens_the_gains_not_the_body():
    """AMP's gains and a narrower action scale; the torque limits, masses and joint ranges stay."""
    soft, default = humanoid_model("amp"), humanoid_model()
    ratio = soft.actuator_gainprm[:, 0] / default.actuator_gainprm[:, 0]
    assert 0.5 <= ratio.min() and ratio.max() <= 0.6
    np.testing.assert_array_equal(soft.actuator_forcerange, default.actuator_forcerange)
    np.testing.assert_array_equal(soft.jnt_range, default.jnt_range)
    np.testing.assert_array_equal(soft.body_mass, default.body_mass)
    for a in range(soft.nu):  # stability: armature still follows the (softer) gain
        dof = soft.jnt_dofadr[soft.actuator_trnid[a, 0]]
        assert soft.dof_armature[dof] == pytest.approx(ARMATURE_FACTOR * soft.actuator_gainprm[a, 0] * TIMESTEP**2, rel=1e-3)
    (_, narrow), (_, wide) = action_offset_scale(soft, "amp"), action_offset_scale(default)
    assert all(n <= w for n, w in zip(narrow, wide)) and sum(narrow) < 0.9 * sum(wide)


def test_the_amp_action_scale_reaches_every_pose_of_the_motion_set():
    """The amp actuation sets its action scale from limits that admit every frame of motion set v2
    and its mirrors: a narrower scale than the clips need would leave poses no action can ask for."""
    import json
    from pathlib import Path

    from tasktokens.assets.humanoid import get_actuation
    from tasktokens.envs.motion import mirror_qpos

    folder = Path(__file__).resolve().parents[2] / "tasktokens" / "data" / "motions_v2"
    meta, arrays = json.loads((folder / "clips.json").read_text()), np.load(folder / "clips.npz")
    names = meta["joint_names"]  # the hinges, in qpos order from qpos[7]
    qpos = np.concatenate([q for c in meta["clips"] for q in (arrays[c], mirror_qpos(arrays[c], names))])
    amp = get_actuation("amp")
    for i, name in enumerate(names):
        lo, hi = amp.scale_limits(name)
        assert lo - 1e-9 <= qpos[:, 7 + i].min() and qpos[:, 7 + i].max() <= hi + 1e-9, name


def test_the_amp_actuation_asks_about_amps_torque_per_unit_of_action():
    """benchmarks/action_torque.py: our default asks 1.7-4.0x the torque AMP's humanoid asks for one
    unit of action, the amp actuation 0.7-1.7x (the claim in assets/humanoid.py)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "action_torque.py"
    spec = importlib.util.spec_from_file_location("action_torque", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    for actuation, (low, high) in (("deepmimic", (1.65, 4.05)), ("amp", (0.7, 1.75))):
        ratios = [t / bench.amp_torque_per_action(n) for n, t in bench.torque_per_action(actuation).items()]
        assert len(ratios) == len(bench.AMP) and low <= min(ratios) and max(ratios) <= high, (actuation, ratios)
