import numpy as np

from tasktokens.envs import MotionLibrary
from tasktokens.envs.pose_index import PoseIndex


def _turned(frames: dict, yaw: np.ndarray, shift: np.ndarray) -> dict:
    """Frames (N, bodies, ...) turned by yaw (N,) about the world's vertical axis, then shifted (N, 2)."""
    c, s, zero, one = np.cos(yaw), np.sin(yaw), np.zeros_like(yaw), np.ones_like(yaw)
    rz = np.stack((c, -s, zero, s, c, zero, zero, zero, one), -1).reshape(-1, 1, 3, 3)
    out = {key: (rz @ frames[key][..., None])[..., 0] for key in ("pos", "lin_vel")}
    out["pos"][..., :2] += shift[:, None]
    out["rot"] = rz @ frames["rot"]
    return out


def test_a_library_pose_turned_and_shifted_is_matched_with_that_turn_and_shift():
    motion = MotionLibrary(["walk", "run"], mirror=False)
    index = PoseIndex(motion, dt=1 / 30, margin=0.4)
    assert index.time.max() <= motion.lengths.max().item() - 0.4 + 1e-9  # a future is left to track
    picks = np.array([5, len(index) - 3])
    frames = motion.body_frames(index.clip[picks], index.time[picks])
    query = _turned(frames, np.array([2.5, -1.0]), np.array([[3.0, -7.0], [0.5, 0.2]]))
    match = index.nearest(query["pos"], query["lin_vel"], query["rot"])
    assert match.clip.tolist() == index.clip[picks].tolist() and match.distance.max() < 1e-6
    # The matched frame (a looping clip's same phase, maybe another cycle) put back by the match's
    # turn and shift lies on the query.
    back = _turned(motion.body_frames(match.clip, match.time), match.turn, match.shift)
    np.testing.assert_allclose(back["pos"], query["pos"], atol=1e-6)
    np.testing.assert_allclose(back["rot"], query["rot"], atol=1e-6)


def test_a_pose_between_frames_matches_a_neighbour_at_a_small_distance():
    motion = MotionLibrary(["walk"], mirror=False)
    index = PoseIndex(motion, dt=1 / 30)
    frames = motion.body_frames(np.array([0]), np.array([0.5 + 1 / 60]))
    match = index.nearest(frames["pos"], frames["lin_vel"], frames["rot"])
    assert 0 < match.distance[0] < 0.1
    back = _turned(motion.body_frames(match.clip, match.time), match.turn, match.shift)
    assert np.abs(back["pos"] - frames["pos"]).max() < 0.05  # half a frame of motion apart
