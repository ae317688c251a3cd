import numpy as np
import pytest

from tasktokens.envs import MotionLibrary
from tasktokens.envs.motion import default_motion_dir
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


def test_asked_for_a_travel_the_index_picks_the_branch_that_travels_so():
    # 1.9 s into the branch clips their shared 2 s walk is one pose; over the next second each
    # goes its own way: faster, to a stop, into an arc.
    branches = ["walk_then_faster", "walk_then_stop", "walk_then_arc2"]
    motion = MotionLibrary(branches, mirror=False, path=default_motion_dir().with_name("motions_v2"))
    index = PoseIndex(motion, dt=1 / 30, margin=0.4)
    at = [np.flatnonzero((index.clip == c) & np.isclose(index.time, 1.9))[0] for c in range(len(branches))]
    frames = motion.body_frames(np.zeros(1, dtype=np.int64), np.array([1.9]))
    yaw = np.array([1.0])
    query = _turned(frames, yaw, np.array([[2.0, -3.0]]))
    assert index.nearest(query["pos"], query["lin_vel"], query["rot"]).distance[0] < 1e-6
    c, s = np.cos(yaw[0]), np.sin(yaw[0])
    for clip, frame in enumerate(at):
        tx, ty = index.travel[frame]
        asked = np.array([[c * tx - s * ty, s * tx + c * ty]])  # that branch's travel, turned as the query
        match = index.nearest(query["pos"], query["lin_vel"], query["rot"], travel=asked, slack=0.1)
        assert match.clip[0] == clip and match.distance[0] < 1e-6
    travel = index.travel[at]  # the branches are what the test needs: three ways apart
    assert np.linalg.norm(travel[:, None] - travel[None], axis=-1)[np.triu_indices(3, 1)].min() > 0.05
    with pytest.raises(ValueError, match="slack must be >= 0"):
        index.nearest(query["pos"], query["lin_vel"], query["rot"], travel=asked, slack=-1.0)
    only_stop = np.array([False, True, False])
    assert index.nearest(query["pos"], query["lin_vel"], query["rot"], clips=only_stop).clip[0] == 1
