import math

import numpy as np
import pytest
import torch

from tasktokens import keys
from tasktokens.envs import HumanoidEnv, make_env
from tasktokens.envs import priors as P
from tasktokens.envs.tasks import StrikeTask
from tasktokens.envs.text import KICK, WALK_UPRIGHT, embed, shipped


def _standing(task, n=3, yaw=0.0, priors="jc"):
    env = HumanoidEnv(task, num_envs=n, random_heading=False, fall_height=0.0, seed=0, priors=priors)
    env.reset()
    qpos = np.tile(env.model.qpos0, (n, 1))[:, :35]
    qpos[:, 3:7] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
    env.set_state(torch.arange(n), qpos, np.zeros((n, 34)))
    return env


def _encode(env, frames):
    return P.encode_targets(frames, P.PriorState.of(env), [env.body_index(b) for b in P.CONDITIONABLE_BODIES])


def test_targets_at_the_current_pose_encode_as_zero_offsets_and_identity():
    env = _standing(None, yaw=0.7)
    ctx = P.PriorState.of(env)
    bodies = [env.body_index(b) for b in P.CONDITIONABLE_BODIES]
    frames = P.TargetFrames.hidden(3)
    frames.pos[:] = ctx.bodies.pos[:, bodies].unsqueeze(1)
    from tasktokens.envs.rotations import quat_to_matrix

    frames.rot[:] = quat_to_matrix(ctx.bodies.quat[:, bodies]).unsqueeze(1)
    frames.slots[:] = True
    frames.visible[:, :5] = True
    out = _encode(env, frames)
    per_body = out[P.TARGETS][:, 0, : 6 * 18].view(3, 6, 18)
    torch.testing.assert_close(per_body[..., :3], torch.zeros(3, 6, 3), atol=1e-6, rtol=0)  # vs the body
    torch.testing.assert_close(per_body[..., 6:12], torch.tensor([1.0, 0, 0, 0, 0, 1]).expand(3, 6, 6), atol=1e-6, rtol=0)
    assert (out[P.TARGETS][:, 5:] == 0).all()  # hidden tokens carry nothing
    assert out[P.TARGET_MASK][0].tolist() == [True] * 5 + [False] * 6
    assert out[P.TARGET_SLOTS][:, 5:].sum() == 0


def test_hidden_slots_are_zero_and_encoding_is_heading_invariant():
    def encoded(yaw):
        env = _standing(None, yaw=yaw)
        frames = P.TargetFrames.hidden(3)
        local = torch.tensor([1.0, 0.5, 0.9], dtype=torch.float64)
        frames.pos[:, :, 0] = P.yaw_matrix(torch.tensor(yaw, dtype=torch.float64)) @ local
        frames.slots[:, :, 0, P.TRANSLATION] = True
        frames.visible[:] = True
        return _encode(env, frames)[P.TARGETS]

    a, b = encoded(0.0), encoded(2.0)
    torch.testing.assert_close(a, b, atol=1e-5, rtol=0)
    assert (a[:, :, 6:18] == 0).all()  # the pelvis rotation slot is hidden


def test_direction_prior_walks_the_pelvis_along_the_target():
    from tasktokens.envs.tasks import DirectionTask

    env = _standing(DirectionTask())  # facing +x
    task = env.task
    task.set_goal(np.arange(3), [0.0, 0.0, 0.0], [1.0, 2.0, 0.0])
    prior = task.prior(P.PriorState.of(env))
    frames = prior.frames
    assert frames.visible[0].nonzero().squeeze(-1).tolist() == [9, 10]
    root = env.sim.bodies().pos[:, 0, :2]
    ahead = frames.pos[:, 9, P.PELVIS, :2] - root
    torch.testing.assert_close(ahead, torch.tensor([[10 / 30, 0.0], [2 * 10 / 30, 0.0], [0.0, 0.0]], dtype=torch.float64),
                               atol=1e-6, rtol=0)
    assert frames.slots[0, 9, P.PELVIS].all() and frames.slots[0, 9, P.ROOT, P.TRANSLATION]
    assert frames.slots[0, 10, P.PELVIS].tolist() == [True, False] and frames.time[0, 10] == 1.0


@pytest.mark.parametrize("heading", [0.0, 3.0])  # 3.0: the shorter turns cross +-pi
def test_walking_prior_turns_toward_the_goal_at_the_turn_rate(heading):
    """A goal to the side or behind is reached by an arc at TURN_RATE, not by an instant turn: the
    targets match a fine numerical integration of a heading that turns at the rate, then holds."""
    from tasktokens.envs.tasks import DirectionTask

    env = _standing(DirectionTask(), yaw=heading)
    turns, speeds = [math.pi / 2, -0.2, math.pi - 0.01], [2.0, 1.0, 1.5]
    env.task.set_goal(np.arange(3), [heading + t for t in turns], speeds)
    frames = env.task.prior(P.PriorState.of(env)).frames
    root = env.sim.bodies().pos[:, 0, :2]
    for i, (turn, speed) in enumerate(zip(turns, speeds)):
        for token in (9, 10):
            tau = float(frames.time[i, token])
            steps = 10_000
            t = (np.arange(steps) + 0.5) * tau / steps
            yaw = heading + np.sign(turn) * np.minimum(P.TURN_RATE * t, abs(turn))
            path = speed * tau / steps * np.stack((np.cos(yaw), np.sin(yaw)), -1).sum(0)
            np.testing.assert_allclose(frames.pos[i, token, P.PELVIS, :2] - root[i], path, atol=1e-6)
            final = heading + np.sign(turn) * min(P.TURN_RATE * tau, abs(turn))
            np.testing.assert_allclose(frames.root_vel[i, token, :2], speed * np.array([math.cos(final), math.sin(final)]),
                                       atol=1e-6)
            np.testing.assert_allclose(frames.rot[i, token, P.PELVIS, :2, 0], [math.cos(final), math.sin(final)], atol=1e-6)
            assert math.cos(float(frames.root_yaw[i, token]) - final) == pytest.approx(1.0)
    assert math.sin(float(frames.root_yaw[1, 10]) - heading) == pytest.approx(math.sin(-0.2))  # done within 1 s


def test_steering_prior_walks_straight_and_turns_its_facing_at_the_turn_rate():
    from tasktokens.envs.tasks import SteeringTask

    env = _standing(SteeringTask())  # facing +x
    task = env.task
    task.set_goal(np.arange(3), math.pi / 2, 1.5)  # walk to the left, sideways at first
    task.set_facing(np.arange(3), [0.5, math.pi / 2, 0.0])
    frames = task.prior(P.PriorState.of(env)).frames
    assert frames.visible[0].nonzero().squeeze(-1).tolist() == [4, 5, 6, 7, 8, 9, 10]
    root = env.sim.bodies().pos[:, 0, :2]
    torch.testing.assert_close(frames.pos[:, 9, P.PELVIS, :2] - root, torch.tensor([[0.0, 1.5 / 3]] * 3, dtype=torch.float64),
                               atol=1e-9, rtol=0)
    torch.testing.assert_close(frames.root_vel[:, 5, :2], torch.tensor([[0.0, 1.5]] * 3, dtype=torch.float64),
                               atol=1e-9, rtol=0)
    face = [0.5, P.TURN_RATE * 1.0, 0.0]  # the far token, 1 s ahead: turned, turning, kept
    head_x_axis = frames.rot[:, 10, P.HEAD, :2, 0]
    torch.testing.assert_close(head_x_axis, torch.tensor([[math.cos(f), math.sin(f)] for f in face], dtype=torch.float64),
                               atol=1e-9, rtol=0)
    assert frames.slots[0, 10, P.HEAD].all() and frames.slots[0, 5, P.ROOT].all()


def test_reach_prior_is_the_far_right_hand_target():
    from tasktokens.envs.tasks import ReachTask

    env = _standing(ReachTask())
    task = env.task
    task.tracker.steps[:] = [0, 40, 58]
    frames = task.prior(P.PriorState.of(env)).frames
    assert frames.visible.sum(-1).tolist() == [1, 1, 1] and frames.visible[:, 10].all()
    torch.testing.assert_close(frames.pos[:, 10, P.RIGHT_HAND], torch.from_numpy(task.target))
    torch.testing.assert_close(frames.time[:, 10], torch.tensor([50, 10, 3], dtype=torch.float64) / 30)


def test_strike_finite_state_machine_phases():
    env = _standing(StrikeTask(), n=3, priors="jc")
    task = env.task
    adr = task.qpos_adr
    for i, (x, tilt) in enumerate(((5.0, 0.0), (1.5, 0.0), (1.5, 85.0))):  # approach, kick, done
        t = math.radians(tilt)
        env.sim.qpos[i, adr : adr + 7] = [x, 0.0, 0.9, math.cos(t / 2), math.sin(t / 2), 0, 0]
    env.sim.forward(np.arange(3))
    ctx = env._context(None)
    task.after_step(ctx)
    task.reward(ctx)  # measures the box
    out = env.priors(ctx)
    assert out[P.TARGET_MASK].any(-1).tolist() == [True, False, False]  # near the box: the task token alone
    assert not out[P.TEXT_MASK].any() and not out[P.TEXT].any()  # text off in every phase (the reference's)
    with_text = _standing(StrikeTask(), n=3, priors="jc+text")
    assert not with_text.priors(with_text._context(None))[P.TEXT_MASK].any()  # even in a text mode
    approach = task.prior(P.PriorState.of(env)).frames
    to_box = approach.pos[0, 9, P.PELVIS, :2] - env.sim.bodies().pos[0, 0, :2]
    assert to_box[0] > 0 and abs(to_box[1]) < 1e-9  # walks straight at the box


def test_prior_modes():
    env = make_env("direction", 2, seed=0, priors="text")
    td = env.reset()
    assert td[P.TEXT_MASK].all() and not td[P.TARGET_MASK].any()
    torch.testing.assert_close(td[P.TEXT][0], embed([WALK_UPRIGHT])[0])
    assert keys.PRIOR not in make_env("direction", 2, seed=0).reset().keys()
    td = make_env("long_jump", 2, seed=0, priors="jc+text").reset()
    assert not td[P.TARGET_MASK].any() and td[P.TEXT_MASK].all()  # Long Jump has no joint prior
    with pytest.raises(ValueError, match="priors must be one of"):
        make_env("direction", 2, priors="telepathy")


def test_shipped_text_embeddings():
    table = shipped()
    assert {WALK_UPRIGHT, KICK}.issubset(table) and len(table) >= 20
    vectors = np.stack(list(table.values()))
    np.testing.assert_allclose(np.linalg.norm(vectors, axis=1), 1.0, atol=1e-5)
    assert len(np.unique(vectors.round(4), axis=0)) == len(table)


def test_walking_heights_match_the_walk_clip(motion):
    walk = motion.clip_index("walk")
    n = int(motion.num_frames[walk])
    ref = motion.state(torch.full((n,), walk), torch.arange(n, dtype=torch.float64) / motion.fps)
    head = motion.model.body("head").id - 1
    assert ref.body_pos[:, 0, 2].mean() == pytest.approx(P.PELVIS_WALK_HEIGHT, abs=0.01)
    assert ref.body_pos[:, head, 2].mean() == pytest.approx(P.HEAD_WALK_HEIGHT, abs=0.01)


@pytest.mark.parametrize("num_envs", [1, 8])
@pytest.mark.parametrize("mode", P.PRIOR_MODES)
@pytest.mark.parametrize("task", ["direction", "steering", "reach", "strike", "long_jump"])
def test_check_env_specs_every_task_and_prior_mode(motion, task, mode, num_envs):
    from torchrl.envs.utils import check_env_specs

    check_env_specs(make_env(task, num_envs, seed=0, priors=mode, motion=motion), seed=0)


def test_tracking_prior_is_the_reference_future(motion):
    env = make_env("tracking", 4, seed=0, priors="jc", motion=motion).base_env
    env.reset()
    task = env.task
    frames = task.prior(P.PriorState.of(env)).frames
    assert frames.visible.all() and frames.slots.all()
    ref = task._reference(1)
    pelvis = env.body_index("pelvis")
    np.testing.assert_allclose(frames.pos[:, 0, P.PELVIS].numpy(), ref["pos"][:, pelvis])
    far = frames.time[:, P.NUM_TARGETS - 1]
    assert ((far >= 0.5) & (far <= 2.0)).all()
