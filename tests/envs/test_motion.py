import mujoco
import numpy as np
import pytest
import torch

from tasktokens.envs import MotionLibrary
from tasktokens.envs.motion import mirror_qpos
from tasktokens.envs.rotations import quat_yaw


def _frames(lib, clip):
    n = int(lib.num_frames[clip])
    return lib.state(torch.full((n,), clip), torch.arange(n, dtype=torch.float64) / lib.fps)


def test_core_set_with_mirrors_and_labels(motion):
    assert motion.num_clips == 24
    for name, labels in zip(motion.names, motion.labels):
        assert 1 <= len(labels) <= 3 and all(isinstance(t, str) and t for t in labels), name
    right = motion.labels[motion.clip_index("turn_right0")]
    assert motion.labels[motion.clip_index("turn_right0_mirror")] == [t.replace("right", "left") for t in right]


def test_walk_is_physically_sane(motion):
    walk = motion.clip_index("walk")
    ref = _frames(motion, walk)
    assert 0.75 <= ref.qpos[:, 2].min() and ref.qpos[:, 2].max() <= 1.0
    _, _, lowest = motion.pose(torch.full((len(ref.qpos),), walk), torch.arange(len(ref.qpos)) / motion.fps)
    assert lowest.min() > -0.02  # feet never 2 cm inside the floor
    cycle = 38 / 30  # one gait cycle of the converted clip
    step = motion.state(torch.tensor([walk, walk]), torch.tensor([2.0, 2.0 + cycle], dtype=torch.float64))
    advance = (step.qpos[1, :2] - step.qpos[0, :2]).norm()
    assert 1.1 < advance < 1.3


@pytest.mark.parametrize("clip", range(24))
def test_kinematic_replay_matches_library_bodies(motion, clip):
    ref = _frames(motion, clip)
    model = motion.model
    data = mujoco.MjData(model)
    worst = 0.0
    for qpos, body_pos in zip(ref.qpos.numpy(), ref.body_pos.numpy()):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        worst = max(worst, np.abs(data.xpos[1:] - body_pos).max())
    assert worst < 1e-3


def test_clips_stay_within_joint_ranges(motion):
    model = motion.model
    hinge_range = model.jnt_range[1:]
    angles = motion._qpos[:, 7:]
    assert (angles >= torch.from_numpy(hinge_range[:, 0]) - 1e-6).all()
    assert (angles <= torch.from_numpy(hinge_range[:, 1]) + 1e-6).all()


def test_qvel_integrates_to_the_next_frame(motion):
    """Central-difference qvel, integrated by MuJoCo over one frame, lands near the next frame.

    The root's angular velocity must be in the body frame (MuJoCo's free-joint convention): read
    as world-frame, the spin clip's median error is 0.055 rad instead of 0.004.
    """
    model = motion.model
    for name in ("walk", "spin", "spinkick", "turn_left1_mirror"):
        ref = _frames(motion, motion.clip_index(name))
        root_angle, position, hinge = [], [], []
        for t in range(1, len(ref.qpos) - 2):
            q = ref.qpos[t].numpy().copy()
            mujoco.mj_integratePos(model, q, ((ref.qvel[t] + ref.qvel[t + 1]) / 2).numpy(), 1 / motion.fps)
            target = ref.qpos[t + 1].numpy()
            root_angle.append(2 * np.arccos(min(1.0, abs(np.dot(q[3:7], target[3:7])))))
            position.append(np.abs(q[:3] - target[:3]).max())
            hinge.append(np.abs(q[7:] - target[7:]))
        assert np.median(root_angle) < 0.02 and max(root_angle) < 0.1, name
        assert max(position) < 0.02 and np.median(hinge) < 0.02, name


def test_body_velocities_match_position_differences(motion):
    walk = motion.clip_index("walk")
    t = torch.linspace(1.0, 3.0, 50, dtype=torch.float64)
    a, b = motion.state(torch.full((50,), walk), t - 1 / 30), motion.state(torch.full((50,), walk), t + 1 / 30)
    mid = motion.state(torch.full((50,), walk), t)
    central = (b.body_pos - a.body_pos) * 15
    per_body = (central - mid.body_lin_vel).norm(dim=-1).median(dim=0).values
    assert per_body.max() < 0.1, per_body  # every body's own velocity, not a neighbour's


def test_mirror_is_an_involution_and_reflects_bodies(motion):
    q = motion._qpos[:200].numpy()
    np.testing.assert_allclose(mirror_qpos(mirror_qpos(q, motion.joint_names), motion.joint_names), q)
    kick, mirrored = motion.clip_index("kick"), motion.clip_index("kick_mirror")
    times = torch.tensor([0.3, 0.7, 1.1], dtype=torch.float64)
    a, b = motion.state(torch.full((3,), kick), times), motion.state(torch.full((3,), mirrored), times)
    right_foot = motion.model.body("right_foot").id - 1
    left_foot = motion.model.body("left_foot").id - 1
    np.testing.assert_allclose(b.body_pos[:, left_foot].numpy(), a.body_pos[:, right_foot].numpy() * [1, -1, 1], atol=1e-6)


def test_turning_loops_keep_turning(motion):
    clip = motion.clip_index("turn_left0")
    period = 37 / 30
    ref = motion.state(torch.full((3,), clip), torch.tensor([0.0, period, 2 * period], dtype=torch.float64))
    yaw = quat_yaw(ref.qpos[:, 3:7])
    turn1, turn2 = yaw[1] - yaw[0], yaw[2] - yaw[1]
    assert turn1 > 0.2 and abs(turn1 - turn2) < 1e-6
    assert motion.lengths[clip] >= 10.0


def test_sampling_and_bad_queries(motion):
    g = torch.Generator().manual_seed(0)
    clip, times = motion.sample(1000, g)
    assert ((times >= 0) & (times <= motion.lengths[clip])).all()
    assert len(clip.unique()) == motion.num_clips
    with pytest.raises(ValueError, match="within"):
        motion.state(torch.tensor([0]), torch.tensor([motion.lengths[0] + 1.0]))
    with pytest.raises(ValueError, match="finite"):
        motion.sample(4, g, weights=torch.full((motion.num_clips,), float("nan")))
    with pytest.raises(ValueError, match="unknown clips"):
        MotionLibrary(["moonwalk"])
    with pytest.raises(ValueError, match="loop_duration"):
        MotionLibrary(["walk"], loop_duration=0)


def test_numpy_body_frames_match_the_torch_state(motion):
    from tasktokens.envs.rotations import quat_to_matrix

    clip, times = motion.sample(200, torch.Generator().manual_seed(1))
    ref = motion.state(clip, times)
    fast = motion.body_frames(clip.numpy(), times.numpy())
    np.testing.assert_allclose(fast["pos"], ref.body_pos.numpy(), atol=1e-12)
    np.testing.assert_allclose(fast["lin_vel"], ref.body_lin_vel.numpy(), atol=1e-12)
    np.testing.assert_allclose(fast["rot"], quat_to_matrix(ref.body_quat).numpy(), atol=1e-2)  # nlerp vs slerp
    np.testing.assert_allclose(fast["hinges"], ref.qpos[:, 7:].numpy(), atol=1e-12)
    np.testing.assert_allclose(fast["hinge_vel"], ref.qvel[:, 6:].numpy(), atol=1e-12)
    with pytest.raises(ValueError, match="within"):
        motion.body_frames(np.array([0]), np.array([-1.0]))
