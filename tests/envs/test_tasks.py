import math

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from tasktokens import keys
from tasktokens.envs import HumanoidEnv, make_env
from tasktokens.envs.tasks import DirectionTask, ReachTask, SteeringTask
from tasktokens.envs.tasks.direction import direction_reward
from tasktokens.envs.tasks.segments import SegmentTracker

GOAL_TASKS = ("direction", "steering", "reach")


@pytest.mark.parametrize("num_envs", [1, 8])
@pytest.mark.parametrize("task", GOAL_TASKS)
def test_check_env_specs(motion, task, num_envs):
    check_env_specs(make_env(task, num_envs, seed=0, motion=motion), seed=0)
    check_env_specs(make_env(task, num_envs, seed=0, motion=motion, eval=True), seed=0)


def test_segments_measure_after_grace_and_failures_stick():
    tracker = SegmentTracker(2, grace_steps=2)
    tracker.start(torch.arange(2), 5)
    ok = torch.tensor([True, True])
    tracker.record(torch.tensor([False, False]))  # inside the grace period: ignored
    tracker.record(ok)
    tracker.record(torch.tensor([True, False]))  # env 1 fails once ...
    tracker.record(ok)
    tracker.record(ok)  # ... and stays failed
    assert tracker.due().all()
    success, valid = tracker.close(tracker.due())
    assert valid.tolist() == [True, True] and success.tolist() == [True, False]
    tracker.start(torch.tensor([1]), 5)  # a new segment starts clean (no cumulative failures)
    for _ in range(5):
        tracker.record(ok)
    success, valid = tracker.close(torch.tensor([False, True]))
    assert success.tolist() == [False, True] and valid.tolist() == [False, True]


def test_a_segment_that_ends_inside_its_grace_period_is_not_counted():
    tracker = SegmentTracker(1, grace_steps=60)
    tracker.start(torch.arange(1), 199)
    for _ in range(30):
        tracker.record(torch.tensor([True]))
    assert tracker.close(torch.tensor([True]))[1].tolist() == [False]


@pytest.mark.parametrize("speed_along, ok", [(0.81, True), (0.79, False), (1.19, True), (1.21, False)])
def test_direction_speed_error_threshold(speed_along, ok):
    """19% speed error passes, 21% fails (target 1 m/s along +x)."""
    reward, error = direction_reward(torch.tensor([[speed_along, 0.0]]), torch.tensor([[1.0, 0.0]]), torch.tensor([1.0]))
    assert (error.abs() <= 0.2).item() is ok
    assert reward.item() == pytest.approx(math.exp(-10 * (1 - speed_along) ** 2))


def test_direction_reward_terms():
    direction, speed = torch.tensor([[1.0, 0.0]]), torch.tensor([2.0])
    sideways, _ = direction_reward(torch.tensor([[2.0, 3.0]]), direction, speed)
    assert sideways.item() == pytest.approx(math.exp(-0.1 * 9.0))  # tangential speed, as a norm
    backwards, _ = direction_reward(torch.tensor([[-0.6, 0.0]]), direction, speed)
    assert backwards.item() == 0.0
    _, still = direction_reward(torch.tensor([[0.3, 0.0]]), direction, torch.tensor([0.0]))
    assert still.item() == pytest.approx(-0.3)  # for a stand-still target the error is absolute


def _env(task, n=2):
    env = HumanoidEnv(task, num_envs=n, random_heading=False, fall_height=0.0, seed=0)
    env.reset()
    return env


def _run_segment(env, set_pose, steps):
    """Step the task's bookkeeping with the pose set_pose(env) puts in place at every step."""
    task = env.task
    results = None
    for _ in range(steps):
        set_pose(env)
        ctx = env._context(torch.zeros(env.num_envs, 28))
        task.reward(ctx)
        success, valid = task.update(ctx, torch.zeros(env.num_envs, dtype=torch.bool))
        if valid.any():
            results = (success, valid)
    return results


def test_direction_success_at_19_and_21_percent_error():
    env = _env(DirectionTask())
    task = env.task
    task.set_goal(torch.arange(2), 0.0, 1.0)
    dt = env.control_dt
    speeds = np.array([0.81, 0.79])

    def walk(env):
        qpos = np.tile(env.model.qpos0, (2, 1))
        qpos[:, 0] = task.prev_root[:, 0].numpy() + speeds * dt
        env.set_state(torch.arange(2), qpos, np.zeros((2, 34)))

    task.prev_root[:] = 0.0
    success, valid = _run_segment(env, walk, 199)
    assert valid.tolist() == [True, True] and success.tolist() == [True, False]


def test_steering_facing_error_44_vs_46_degrees():
    env = _env(SteeringTask())
    task = env.task
    task.set_goal(torch.arange(2), 0.0, 1.0)
    task.set_facing(torch.arange(2), 0.0)
    yaw = torch.tensor([math.radians(44), math.radians(46)], dtype=torch.float64)

    def walk_turned(env):
        qpos = np.tile(env.model.qpos0, (2, 1))
        qpos[:, 0] = task.prev_root[:, 0].numpy() + 1.0 * env.control_dt
        qpos[:, 3:7] = torch.stack([torch.cos(yaw / 2), 0 * yaw, 0 * yaw, torch.sin(yaw / 2)], -1).numpy()
        env.set_state(torch.arange(2), qpos, np.zeros((2, 34)))

    task.prev_root[:] = 0.0
    success, valid = _run_segment(env, walk_turned, 199)
    assert valid.tolist() == [True, True] and success.tolist() == [True, False]


def test_reach_success_at_19_and_21_cm():
    env = _env(ReachTask())
    task = env.task
    task.tracker.start(torch.arange(2), 100)
    hand = env.body_index("right_hand")
    env.set_state(torch.arange(2), np.tile(env.model.qpos0, (2, 1)), np.zeros((2, 34)))
    hand_pos = env.sim.bodies().pos[:, hand].clone()
    task.target[:] = hand_pos + torch.tensor([[0.19, 0.0, 0.0], [0.21, 0.0, 0.0]], dtype=torch.float64)
    reward = task.reward(env._context(None))
    assert reward.tolist() == pytest.approx([math.exp(-4 * 0.19**2), math.exp(-4 * 0.21**2)], rel=1e-4)
    success, valid = _run_segment(env, lambda e: None, 100)  # the pose held still for a whole target
    assert valid.tolist() == [True, True] and success.tolist() == [True, False]


def test_goal_coins_are_drawn_per_env():
    env = HumanoidEnv(DirectionTask(), num_envs=4096, seed=0)
    env.reset()
    task = env.task
    stopped = task.speed == 0
    assert 0 < stopped.sum() < 4096  # the 5% stand-still coin, both outcomes in one reset batch
    before = task.angle.clone()
    task._on_goal_change(torch.arange(4096))
    turn = (task.angle - before).abs()
    turn = torch.minimum(turn, 2 * math.pi - turn)
    assert (turn > 1.6).any() and (turn <= 1.57).float().mean() > 0.7  # fresh (20%) and turned (80%)


def test_goals_are_egocentric(motion):
    env = make_env("reach", 4, seed=0, motion=motion)
    td = env.reset()
    base = env.base_env
    world = base.task.target - base.sim.bodies().pos[:, 0]
    torch.testing.assert_close(td[keys.TASK_GOAL].norm(dim=-1), world.norm(dim=-1).float())
    body_pos = td[keys.TASK, "body_pos"].view(4, 2, 3)
    assert torch.allclose(body_pos[:, 0, :2], torch.zeros(4, 2), atol=1e-6)  # pelvis above the origin


@pytest.mark.parametrize("task", GOAL_TASKS)
def test_random_policy_scores_near_zero(motion, task):
    env = make_env(task, 32, seed=0, eval=True, motion=motion)
    data = env.rollout(300, break_when_any_done=False)
    valid = data["next", keys.SUCCESS_VALID]
    assert valid.sum() >= 64
    assert data["next", keys.SUCCESS][valid].float().mean() < 0.05
