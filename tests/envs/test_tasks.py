import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from tasktokens import keys
from tasktokens.envs import HumanoidEnv, make_env
from tasktokens.envs.tasks import DirectionTask, LongJumpTask, ReachTask, SteeringTask, StrikeTask
from tasktokens.envs.tasks.common import WALK_STARTS
from tasktokens.envs.tasks.direction import direction_reward
from tasktokens.envs.tasks.segments import SegmentTracker

GOAL_TASKS = ("direction", "steering", "reach", "strike", "long_jump")


@pytest.mark.parametrize("num_envs", [1, 8])
@pytest.mark.parametrize("task", GOAL_TASKS)
def test_check_env_specs(motion, task, num_envs):
    check_env_specs(make_env(task, num_envs, seed=0, motion=motion), seed=0)
    check_env_specs(make_env(task, num_envs, seed=0, motion=motion, eval=True), seed=0)


def test_segments_measure_after_grace_and_failures_stick():
    tracker = SegmentTracker(2, grace_steps=2)
    tracker.start(np.arange(2), 5)
    ok = np.array([True, True])
    tracker.record(np.array([False, False]))  # inside the grace period: ignored
    tracker.record(ok)
    tracker.record(np.array([True, False]))  # env 1 fails once ...
    tracker.record(ok)
    tracker.record(ok)  # ... and stays failed
    assert tracker.due().all()
    success, valid = tracker.close(tracker.due())
    assert valid.tolist() == [True, True] and success.tolist() == [True, False]
    tracker.start(np.array([1]), 5)  # a new segment starts clean (no cumulative failures)
    for _ in range(5):
        tracker.record(ok)
    success, valid = tracker.close(np.array([False, True]))
    assert success.tolist() == [False, True] and valid.tolist() == [False, True]


def test_a_segment_that_ends_inside_its_grace_period_is_not_counted():
    tracker = SegmentTracker(1, grace_steps=60)
    tracker.start(np.arange(1), 199)
    for _ in range(30):
        tracker.record(np.array([True]))
    assert tracker.close(np.array([True]))[1].tolist() == [False]


@pytest.mark.parametrize("speed_along, ok", [(0.81, True), (0.79, False), (1.19, True), (1.21, False)])
def test_direction_speed_error_threshold(speed_along, ok):
    """19% speed error passes, 21% fails (target 1 m/s along +x)."""
    reward, error = direction_reward(np.array([[speed_along, 0.0]]), np.array([[1.0, 0.0]]), np.array([1.0]))
    assert bool(abs(error[0]) <= 0.2) is ok
    assert reward[0] == pytest.approx(math.exp(-10 * (1 - speed_along) ** 2))


def test_direction_reward_terms():
    direction, speed = np.array([[1.0, 0.0]]), np.array([2.0])
    sideways, _ = direction_reward(np.array([[2.0, 3.0]]), direction, speed)
    assert sideways[0] == pytest.approx(math.exp(-0.1 * 9.0))  # tangential speed, as a norm
    backwards, _ = direction_reward(np.array([[-0.6, 0.0]]), direction, speed)
    assert backwards[0] == 0.0
    _, still = direction_reward(np.array([[0.3, 0.0]]), direction, np.array([0.0]))
    assert still[0] == pytest.approx(-0.3)  # for a stand-still target the error is absolute


def _env(task, n=2, **kwargs):
    env = HumanoidEnv(task, num_envs=n, random_heading=False, fall_height=0.0, seed=0, **kwargs)
    env.reset()
    return env


def _run_segment(env, set_pose, steps):
    """Step the task's bookkeeping with the pose set_pose(env) puts in place at every step."""
    task = env.task
    results = None
    for _ in range(steps):
        set_pose(env)
        ctx = env._context(np.zeros((env.num_envs, 28)))
        task.after_step(ctx)
        task.reward(ctx)
        success, valid = task.update(ctx, np.zeros(env.num_envs, dtype=bool))
        if valid.any():
            results = (success, valid)
    return results


def test_direction_success_at_19_and_21_percent_error():
    env = _env(DirectionTask())
    task = env.task
    task.set_goal(np.arange(2), 0.0, 1.0)
    dt = env.control_dt
    speeds = np.array([0.81, 0.79])

    def walk(env):
        qpos = np.tile(env.model.qpos0, (2, 1))
        qpos[:, 0] = task.prev_root[:, 0] + speeds * dt
        env.set_state(np.arange(2), qpos, np.zeros((2, 34)))

    task.prev_root[:] = 0.0
    success, valid = _run_segment(env, walk, 199)
    assert valid.tolist() == [True, True] and success.tolist() == [True, False]


def test_steering_facing_error_44_vs_46_degrees():
    env = _env(SteeringTask())
    task = env.task
    task.set_goal(np.arange(2), 0.0, 1.0)
    task.set_facing(np.arange(2), 0.0)
    yaw = np.radians([44.0, 46.0])

    def walk_turned(env):
        qpos = np.tile(env.model.qpos0, (2, 1))
        qpos[:, 0] = task.prev_root[:, 0] + 1.0 * env.control_dt
        qpos[:, 3:7] = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1)
        env.set_state(np.arange(2), qpos, np.zeros((2, 34)))

    task.prev_root[:] = 0.0
    success, valid = _run_segment(env, walk_turned, 199)
    assert valid.tolist() == [True, True] and success.tolist() == [True, False]


def test_reach_success_at_19_and_21_cm():
    env = _env(ReachTask())
    task = env.task
    task.tracker.start(np.arange(2), 100)
    hand = env.body_index("right_hand")
    env.set_state(np.arange(2), np.tile(env.model.qpos0, (2, 1)), np.zeros((2, 34)))
    hand_pos = env.sim.body_arrays().pos[:, hand].copy()
    task.target[:] = hand_pos + [[0.19, 0.0, 0.0], [0.21, 0.0, 0.0]]
    ctx = env._context(None)
    task.after_step(ctx)
    reward = task.reward(ctx)
    assert reward.tolist() == pytest.approx([math.exp(-4 * 0.19**2), math.exp(-4 * 0.21**2)], rel=1e-4)
    success, valid = _run_segment(env, lambda e: None, 100)  # the pose held still for a whole target
    assert valid.tolist() == [True, True] and success.tolist() == [True, False]


def test_goal_coins_are_drawn_per_env():
    env = HumanoidEnv(DirectionTask(), num_envs=4096, seed=0)
    env.reset()
    task = env.task
    stopped = task.speed == 0
    assert 0 < stopped.sum() < 4096  # the 5% stand-still coin, both outcomes in one reset batch
    before = task.angle.copy()
    task._on_goal_change(np.arange(4096))
    turn = np.abs(task.angle - before)
    turn = np.minimum(turn, 2 * math.pi - turn)
    assert (turn > 1.6).any() and (turn <= 1.57).mean() > 0.7  # fresh (20%) and turned (80%)


def test_goals_are_egocentric(motion):
    env = make_env("reach", 4, seed=0, motion=motion)
    td = env.reset()
    base = env.base_env
    world = base.task.target - base.sim.body_arrays().pos[:, 0]
    torch.testing.assert_close(td[keys.TASK_GOAL].norm(dim=-1), torch.from_numpy(np.linalg.norm(world, axis=-1)).float())
    body_pos = td[keys.TASK, "body_pos"].view(4, 2, 3)
    assert torch.allclose(body_pos[:, 0, :2], torch.zeros(4, 2), atol=1e-6)  # pelvis above the origin


@pytest.mark.parametrize("task", GOAL_TASKS)
def test_random_policy_scores_near_zero(motion, task):
    """A quick version of benchmarks/random_policy_success.py (which counts >= 256 windows)."""
    env = make_env(task, 32, seed=0, eval=True, motion=motion)
    data = env.rollout(300, break_when_any_done=False)
    valid = data["next", keys.SUCCESS_VALID]
    assert valid.sum() >= 32
    assert data["next", keys.SUCCESS][valid].float().mean() < 0.1


def _jump_landing(env, jump):
    """Put both envs standing just past the line, so that the mean body x is line + jump[i]."""
    from tasktokens.envs.tasks.long_jump import LINE_X

    qpos = np.tile(env.model.qpos0, (2, 1))
    env.set_state(np.arange(2), qpos, np.zeros((2, 34)))
    offset = env.sim.body_arrays().pos[:, :, 0].mean(-1)  # mean body x of a pose at the origin
    qpos[:, 0] = LINE_X + np.asarray(jump) - offset
    env.set_state(np.arange(2), qpos, np.zeros((2, 34)))


def test_long_jump_success_at_1_6_vs_1_4_m():
    env = _env(LongJumpTask())
    task = env.task
    _jump_landing(env, [1.6, 1.4])
    ctx = env._context(np.zeros((2, 28)))
    task.after_step(ctx)
    reward = task.reward(ctx)
    ended = task.terminated(ctx)
    assert ended.tolist() == [True, True]  # landing ends the episode
    success, valid = task.update(ctx, ended)
    assert valid.tolist() == [True, True] and success.tolist() == [True, False]
    np.testing.assert_allclose(task.jump_length, [1.6, 1.4])
    assert reward[0] > 30 * 1.6 and reward[1] > 30 * 1.4  # the landing bonus


def test_long_jump_corridor_and_no_landing_before_the_line():
    env = _env(LongJumpTask())
    task = env.task
    qpos = np.tile(env.model.qpos0, (2, 1))
    qpos[:, 0] = 5.0
    qpos[1, 1] = 0.6  # outside the 1 m corridor
    env.set_state(np.arange(2), qpos, np.zeros((2, 34)))
    ctx = env._context(np.zeros((2, 28)))
    task.after_step(ctx)
    task.reward(ctx)
    assert task.terminated(ctx).tolist() == [False, True]
    success, valid = task.update(ctx, task.terminated(ctx))
    assert valid.tolist() == [False, True] and not success.any()


def test_long_jump_starts_facing_the_line(motion):
    env = make_env("long_jump", 16, seed=0, motion=motion)
    td = env.reset()
    np.testing.assert_allclose(env.base_env._context(None).heading, np.zeros(16), atol=1e-6)
    torch.testing.assert_close(td[keys.TASK_GOAL][:, 3], torch.full((16,), 20.0))


def _tip_box(env, degrees):
    """Stand the box next to the humanoid, tipped about its x axis by degrees[i]."""
    task = env.task
    tilt = np.radians(degrees)
    pose = np.stack((np.full(2, 3.0), np.zeros(2), np.full(2, 0.9), np.cos(tilt / 2), np.sin(tilt / 2),
                     np.zeros(2), np.zeros(2)), -1)
    env.sim.qpos[:, task.qpos_adr : task.qpos_adr + 7] = pose
    env.sim.forward(np.arange(2))


def test_strike_success_when_tipped_80_not_70_degrees():
    env = _env(StrikeTask())
    task = env.task
    _tip_box(env, [80.0, 70.0])
    ctx = env._context(np.zeros((2, 28)))
    task.after_step(ctx)
    reward = task.reward(ctx)
    assert not task.terminated(ctx).any()
    success, valid = task.update(ctx, np.ones(2, dtype=bool))
    assert valid.tolist() == [True, True] and success.tolist() == [True, False]
    assert reward[0] == 1.0 and reward[1] == pytest.approx(0.6 * (1 - math.cos(math.radians(70))), rel=1e-4)


def test_strike_success_is_the_box_down_at_the_end_and_ends_evaluation_episodes(motion):
    """SPEC: success is the box down at the episode's end, whether the humanoid stands or not; the
    eval env ends the episode at the strike (the reference's success termination), training does not."""
    assert make_env("strike", 1, motion=motion, eval=True).base_env.success_termination
    assert not make_env("strike", 1, motion=motion).base_env.success_termination
    for success_termination in (False, True):
        env = _env(StrikeTask(), success_termination=success_termination)
        _tip_box(env, [80.0, 70.0])
        ctx = env._context(np.zeros((2, 28)))
        env.task.after_step(ctx)
        env.task.reward(ctx)
        assert env.task.terminated(ctx).tolist() == [success_termination, False]
    env.fall_height = 5.0  # every body is below it: both humanoids have fallen
    ctx = env._context(np.zeros((2, 28)))  # the step's context says so (ctx.fallen), read by every hook
    env.task.after_step(ctx)
    assert ctx.fallen.all() and env.task.terminated(ctx).all()
    success, valid = env.task.update(ctx, np.ones(2, dtype=bool))
    assert valid.tolist() == [True, True] and success.tolist() == [True, False]


def test_strike_eval_step_closes_the_window_at_the_strike():
    for success_termination in (True, False):
        env = _env(StrikeTask(), success_termination=success_termination)
        _tip_box(env, [85.0, 0.0])
        out = env.step(TensorDict({keys.ACTION: torch.zeros(2, 28)}, batch_size=[2]))["next"]
        ends = [success_termination, False]
        assert out[keys.DONE].squeeze(-1).tolist() == ends
        assert out[keys.SUCCESS_VALID].squeeze(-1).tolist() == ends and out[keys.SUCCESS].squeeze(-1).tolist() == ends


def test_strike_box_is_placed_per_env_and_terminates_on_a_forbidden_touch(motion):
    env = make_env("strike", 512, seed=0, motion=motion)
    env.reset()
    base = env.base_env
    task = base.task
    box = np.linalg.norm(base.sim.xpos[:, task.box_body, :2] - base.sim.xpos[:, 1, :2], axis=-1)
    assert ((box >= 0.5 - 1e-6) & (box <= 10.0)).all()
    near = box <= 1.5
    assert 0.4 < near.mean() < 0.75  # the 0.5 near coin (plus far draws below 1.5 m)
    twin = _env(StrikeTask())
    qpos = np.tile(twin.model.qpos0, (2, 1))
    qpos[:, twin.model.joint("right_shoulder_y").qposadr[0]] = -math.pi / 2  # right arm pointing forward
    twin.set_state(np.arange(2), qpos[:, :35], np.zeros((2, 34)))
    head = twin.sim.body_arrays().pos[0, twin.body_index("head")]
    hand = twin.sim.body_arrays().pos[1, twin.body_index("right_hand")]
    box = twin.task.qpos_adr
    twin.sim.qpos[0, box : box + 7] = [head[0] - 0.29, head[1], 0.9, 1, 0, 0, 0]  # behind the head: forbidden
    twin.sim.qpos[1, box : box + 7] = [hand[0] + 0.23, hand[1], 0.9, 1, 0, 0, 0]  # at the fist: allowed
    twin.sim.forward(np.arange(2))
    twin.sim.step(1)
    ctx = twin._context(None)
    twin.task.after_step(ctx)
    assert twin.task.terminated(ctx).tolist() == [True, False]
    touching = twin.sim.sensordata[1, 6 * 15 :]
    assert touching[twin.body_index("right_hand")] > 0  # the fist does touch the box


@pytest.mark.parametrize("task", ["direction", "steering", "reach", "strike", "long_jump"])
def test_task_episodes_start_in_a_walk_or_turn_never_a_jump_kick_punch_or_spin(task):
    env = make_env(task, 2, seed=0).base_env
    assert sorted({n.removesuffix("_mirror") for n in env.motion.names}) == sorted(WALK_STARTS)
    assert make_env("tracking", 1).base_env.motion.num_clips == 24  # tracking starts from any clip


def test_direction_counts_each_window_under_the_paper_rule_and_the_one_second_average():
    env = make_env("direction", 2, seed=0, eval=True)
    base = env.base_env
    task = base.task
    td = env.reset()
    task.set_goal(np.arange(2), np.zeros(2), np.full(2, 1.0))  # 1 m/s along +x, a fresh window
    closed = []
    for step in range(200):
        # env 0 oscillates 0.7 <-> 1.3 m/s (outside +-20% at half the steps, 1.0 on average);
        # env 1 holds 1.0 m/s: both by setting the root's position each step, zero action
        speeds = np.array([0.7 if (step // 5) % 2 else 1.3, 1.0])
        qpos = base.sim.qpos[:, : base.nq_humanoid].copy()
        qpos[:, 0] = task.prev_root[:, 0] + speeds * task.dt
        qpos[:, 1] = task.prev_root[:, 1]
        base.sim.set_state(np.arange(2), qpos, base.sim.qvel[:, : base.nv_humanoid].copy())
        out = env.step(td.set("action", torch.zeros(2, 28)))
        td = out["next"]
        if out["next", "success_valid"].any():
            closed.append((out["next", "success"].squeeze(-1).tolist(),
                           out["next", "task", "success_1s"].squeeze(-1).tolist()))
    assert closed and closed[0] == ([False, True], [True, True])  # per step: only the steady env; averaged: both
