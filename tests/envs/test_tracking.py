import numpy as np
import torch
import pytest

from tasktokens import keys
from tasktokens.checkpoints import env_state_dict, load_env_state_dict
from tasktokens.envs import HumanoidEnv, MotionLibrary, make_env
from tasktokens.envs.tasks import TrackingTask
from tasktokens.envs.motion import default_motion_dir
from tasktokens.envs.priors import NEAR_STEPS, TARGET_MASK, TARGET_SLOTS, TARGETS
from tasktokens.envs.observations import heading
from tasktokens.envs.rotations import quat_from_yaw, quat_mul
from tasktokens.envs.tasks.common import wrap_angle
from tasktokens.envs.tasks.tracking import (ASK_SPEEDS, DRIFT, FUTURE_STEPS, REF_ACTION, STILL_SPEED, WALK_FIT_SECONDS,
                                           WALK_PROMPT)


def _env(motion, n=3):
    env = HumanoidEnv(TrackingTask(motion), num_envs=n, reset_mode="motion", motion=motion, seed=0)
    env.reset()
    return env


def _put_on_reference(env):
    task = env.task
    qpos, qvel, _ = (x.numpy() for x in task.motion.pose(torch.from_numpy(task.clip), torch.from_numpy(task.start_time)))
    qpos = qpos.copy()
    qpos[:, 2] += task.lift
    env.set_state(np.arange(env.num_envs), qpos, qvel)
    return qpos, qvel


def test_starts_on_the_reference_and_scores_the_full_reward_there(motion):
    env = _env(motion)
    qpos, qvel = _put_on_reference(env)
    np.testing.assert_allclose(env.sim.qpos[:, :35], qpos)
    ctx = env._context(np.zeros((3, 28)))
    env.task.after_step(ctx)
    reward = env.task.reward(ctx)
    np.testing.assert_allclose(reward, 1.2, atol=1e-3)  # the five terms' weights sum to 1.2
    assert not env.task.terminated(ctx).any() and env.task.error.max() < 2e-3  # frames are interpolated


def test_drifting_a_body_terminates(motion):
    env = _env(motion)
    qpos, qvel = _put_on_reference(env)
    qpos[1, 0] += DRIFT + 0.05
    env.set_state(np.arange(3), qpos, qvel)
    ctx = env._context(np.zeros((3, 28)))
    env.task.after_step(ctx)
    env.task.reward(ctx)
    assert env.task.terminated(ctx).tolist() == [False, True, False]


def test_the_leash_drags_the_reference_after_a_body_that_drifts_as_a_whole(motion):
    env = _env(motion)
    task = env.task
    task.leash = 0.1
    qpos, qvel = _put_on_reference(env)
    qpos[1, 0] += DRIFT + 0.05  # as the drift test: without the leash this ends the episode
    env.set_state(np.arange(3), qpos, qvel)
    ctx = env._context(np.zeros((3, 28)))
    task.after_step(ctx)
    assert not task.terminated(ctx).any()
    np.testing.assert_allclose(task.anchor[1], [DRIFT + 0.05 - 0.1, 0.0], atol=5e-3)
    assert not task.anchor[[0, 2]].any()
    ref = task._reference(0)["pos"]
    assert abs(np.linalg.norm(ctx.bodies.pos[1, 0, :2] - ref[1, 0, :2]) - 0.1) < 1e-9
    now = task.start_time + env.episode_step * task.dt
    np.testing.assert_allclose(task.references_at(now[None])["pos"][0], ref)  # the priors read the same shift
    task.reset(np.array([1]), ctx)
    assert not task.anchor.any()
    with pytest.raises(ValueError, match="leash must be > 0 m"):
        TrackingTask(leash=0.0)


def _turned_and_shifted(qpos, qvel, env_id, yaw, shift):
    """The state of `env_id` turned by `yaw` about the world's vertical axis and shifted on the ground."""
    qpos, qvel = qpos.copy(), qvel.copy()
    c, s = np.cos(yaw), np.sin(yaw)
    turn = np.array([[c, -s], [s, c]])
    qpos[env_id, :2] = turn @ qpos[env_id, :2] + shift
    qpos[env_id, 3:7] = quat_mul(quat_from_yaw(torch.tensor(yaw)), torch.from_numpy(qpos[env_id, 3:7])).numpy()
    qvel[env_id, :2] = turn @ qvel[env_id, :2]  # the free joint's linear velocity is world-frame
    return qpos, qvel


def test_resync_puts_a_drifted_body_on_the_library_frame_that_matches_its_pose(motion):
    env = _env(motion)
    task = env.task
    task.resync = True
    task.start_time[:] = np.round(task.start_time / task.dt) * task.dt  # on the index's frames
    qpos, qvel = _put_on_reference(env)
    qpos, qvel = _turned_and_shifted(qpos, qvel, 1, 1.0, np.array([2.0, -1.0]))  # the same pose, far off
    env.set_state(np.arange(3), qpos, qvel)
    ctx = env._context(np.zeros((3, 28)))
    task.after_step(ctx)
    assert not task.terminated(ctx).any()
    assert task.resyncs.tolist() == [0, 1, 0] and not task.turn[[0, 2]].any()
    assert task.error[1] < 2e-3  # the pose's own frame, turned and shifted onto it
    ref = task._reference(0)
    assert abs(wrap_angle(heading(ref["rot"])[1] - ctx.heading[1])) < 1e-6
    np.testing.assert_allclose(ref["pos"][1, 0, :2], ctx.bodies.pos[1, 0, :2], atol=1e-9)
    for key in ("lin_vel", "ang_vel"):  # the reference's velocities were turned with it
        np.testing.assert_allclose(ref[key][1], getattr(ctx.bodies, key)[1], atol=0.05)
    now = task.start_time + env.episode_step * task.dt
    np.testing.assert_allclose(task.references_at(now[None])["rot"][0], ref["rot"])  # the priors read the same turn
    task.reset(np.array([1]), ctx)
    assert task.resyncs[1] == 1 and task.turn[1] == 0.0 and not task.anchor[1].any()


def test_resync_still_ends_an_episode_that_no_frame_matches(motion):
    env = _env(motion)
    task = env.task
    task.resync = True
    qpos, qvel = _put_on_reference(env)
    qpos[1, 7:] += 0.8  # every hinge bent far: no clip holds the pose
    env.set_state(np.arange(3), qpos, qvel)
    ctx = env._context(np.zeros((3, 28)))
    task.after_step(ctx)
    assert task.terminated(ctx).tolist() == [False, True, False] and task.resyncs[1] == 1


def test_goal_is_the_relative_future_reference(motion):
    env = make_env("tracking", 4, seed=0, motion=motion)
    td = env.reset()
    assert td[keys.TASK_GOAL].shape == (4, len(FUTURE_STEPS) * 15 * 9)


def test_clips_that_fail_are_drawn_more_often(motion):
    env = _env(motion, n=8)
    task = env.task
    before = task.clip_weights() / task.clip_weights().sum()
    task.clip[:] = 0
    for _ in range(50):
        task.drifted[:] = True
        task.update(env._context(None), np.ones(8, dtype=bool))
    after = task.clip_weights() / task.clip_weights().sum()
    assert after[0] > before[0]


def test_episode_ends_with_the_clip(motion):
    env = make_env("tracking", 2, seed=0, motion=motion, fall_height=0.0)
    env.reset()
    task = env.base_env.task
    task.start_time[:] = task._lengths[task.clip] - 2.5 * task.dt  # two steps left
    task.drifted[:] = False
    ctx = env.base_env._context(np.zeros((2, 28)))
    env.base_env.episode_step[:] = 2
    task.after_step(ctx)
    task.reward(ctx)
    assert task.clip_over.all()
    task.drifted[:] = [False, True]
    assert task.truncated(ctx).tolist() == [True, False]  # a drift is a termination, not a time-out


def _steps_on_run_clip(motion, velocity_feedforward: bool) -> int:
    """Steps the reference action alone keeps the run clip (from its start) within DRIFT."""
    task = TrackingTask(motion, velocity_feedforward=velocity_feedforward)
    env = make_env(task, 1, seed=0, motion=motion)
    task.schedule = (np.array([motion.clip_index("run")]), np.zeros(1))
    td = env.reset()
    for steps in range(30):
        td["action"] = td[REF_ACTION]
        td = env.step(td)["next"]
        if td["done"].any():
            return steps
    return 30


def test_velocity_feedforward_keeps_a_fast_clip_on_track(motion):
    # PD targets of the reference pose alone lag kv/kp = 0.1 s: a body drifts past DRIFT after 2
    # steps of the run clip; with the feed-forward after 11
    assert _steps_on_run_clip(motion, velocity_feedforward=False) <= 3
    assert _steps_on_run_clip(motion, velocity_feedforward=True) >= 8


def test_clips_are_drawn_by_failure_whatever_their_length(motion):
    env = _env(motion, n=2)
    task = env.task
    kick, walk = motion.clip_index("kick"), motion.clip_index("walk")  # 1.5 s and 10 s
    weights = task.clip_weights()
    assert weights[kick] == weights[walk]
    task.failure[kick] = 1.0
    assert task.clip_weights()[kick] > task.clip_weights()[walk]


def test_the_curriculum_travels_in_the_env_state_dict(motion):
    env = make_env("tracking", 2, seed=0, motion=motion)
    env.base_env.task.failure[:] = np.linspace(0, 1, motion.num_clips)
    state = env_state_dict(env)
    other = make_env("tracking", 2, seed=1, motion=motion)
    load_env_state_dict(other, state, "saved.pt")
    assert (other.base_env.task.failure == env.base_env.task.failure).all()
    fewer = make_env("tracking", 2, seed=0, motion=MotionLibrary(["walk", "run"]))
    with pytest.raises(ValueError, match="failure rates are of clips"):
        load_env_state_dict(fewer, state, "saved.pt")
    direction = make_env("direction", 2)
    with pytest.raises(ValueError, match="state is of a tracking env, this is a direction env"):
        load_env_state_dict(direction, state, "saved.pt")
    with pytest.raises(ValueError, match="direction task keeps no state"):
        direction.base_env.task.load_state_dict(state["base_env"]["_extra_state"]["task"])


def test_walk_prompts_condition_locomotion_episodes_as_directions_jc_prior():
    motion = MotionLibrary(["walk", "stand_then_still", "kick"], path=default_motion_dir().with_name("motions_v2"))
    task = TrackingTask(walk_prompts=1.0)
    task.schedule = (np.arange(motion.num_clips), np.full(motion.num_clips, 0.5))
    td = make_env(task, motion.num_clips, seed=0, priors="jc", motion=motion).reset()
    locomotion = np.array([not name.startswith("kick") for name in motion.names])
    assert (td[WALK_PROMPT].reshape(-1).numpy() == locomotion).all()
    direction = make_env("direction", 1, seed=0, priors="jc").reset()
    for key in (TARGET_SLOTS, TARGET_MASK):
        assert torch.equal(td[key][locomotion], direction[key].expand(int(locomotion.sum()), *direction[key].shape[1:]))
    assert td[TARGET_MASK][~locomotion].all()  # the kick keeps its own future, every token shown
    start, ahead = (motion.body_frames(np.arange(motion.num_clips), np.full(motion.num_clips, t))["pos"][:, 0, :2]
                    for t in (0.5, 0.5 + WALK_FIT_SECONDS))
    speed = np.linalg.norm(ahead - start, axis=-1) / WALK_FIT_SECONDS
    root_velocity = td[TARGETS][:, NEAR_STEPS - 1, 108:111].norm(dim=-1).numpy()  # the t+10 root entry
    walk, stand = (np.array([name.startswith(prefix) for name in motion.names]) for prefix in ("walk", "stand"))
    assert (speed[walk] > 0.5).all() and (speed[stand] < STILL_SPEED).all()  # the clips are what the test needs
    np.testing.assert_allclose(root_velocity[walk], speed[walk], rtol=1e-5)
    assert (root_velocity[stand] == 0).all()  # prompted to stand still


def test_walk_prompts_are_off_by_default_and_a_probability():
    env = make_env("tracking", 4, seed=0, priors="jc")
    assert not env.reset()[WALK_PROMPT].any()
    env.base_env.task.walk_prompts = 1.0
    assert env.reset()[WALK_PROMPT].any()
    env.base_env.task.walk_prompts = 0.0  # a share set back to 0 clears the flags at the next reset
    assert not env.reset()[WALK_PROMPT].any()
    with pytest.raises(ValueError, match="walk_prompts must be a probability"):
        TrackingTask(walk_prompts=1.5)


def test_ask_prompts_prompt_a_drawn_goal_and_match_the_reference_to_it():
    motion = MotionLibrary(["walk_then_faster", "walk_then_stop", "kick"], mirror=False,
                           path=default_motion_dir().with_name("motions_v2"))
    task = TrackingTask(walk_prompts=0.0, ask_prompts=1.0)
    task.schedule = (np.array([0, 0, 2]), np.array([1.9, 1.9, 0.5]))  # the shared walk, 0.1 s before the branches part
    env = make_env(task, 3, seed=0, priors="jc", motion=motion)
    td = env.reset()
    assert td[WALK_PROMPT].reshape(-1).tolist() == [True, True, False] and task.ask.tolist() == [True, True, False]
    speeds = task.ask_speed[:2]
    assert ((speeds == 0) | ((speeds > ASK_SPEEDS[0]) & (speeds < ASK_SPEEDS[1]))).all()
    root_velocity = td[TARGETS][:2, NEAR_STEPS - 1, 108:111].norm(dim=-1).numpy()  # the t+10 root entry
    np.testing.assert_allclose(root_velocity, speeds, rtol=1e-5)  # the prompt asks the drawn speed
    base = env.base_env
    qpos, qvel = _put_on_reference(base)
    base.episode_step[:] = 1  # a matching step, the body still on its reference
    task.start_time[:] -= task.dt
    facing = heading(base._context(np.zeros((3, 28))).bodies.rot)[0]
    task.ask_direction[:2] = [np.cos(facing), np.sin(facing)]
    task.ask_speed[:2] = [0.0, 1.6]  # stop; speed up straight on
    ctx = base._context(np.zeros((3, 28)))
    task.after_step(ctx)
    assert task.clip.tolist() == [1, 0, 2] and task.switches.tolist() == [1, 0, 0]
    assert task.error.max() < 0.03  # the matched frames lie on the body (within the slack: a few cm)
    task.clip[:2], task.start_time[:2] = 0, 1.9 - task.dt
    task.ask_speed_cap = 0.6  # the matcher looks for 0.6 m/s at most: the stop's pace, not the speed-up's
    task.after_step(ctx)
    assert task.clip.tolist() == [1, 1, 2]
    with pytest.raises(ValueError, match="walk_prompts \\+ ask_prompts must be at most 1"):
        TrackingTask(walk_prompts=0.6, ask_prompts=0.5)
    with pytest.raises(ValueError, match="ask_prompts must be a probability"):
        TrackingTask(ask_prompts=-0.1)
    with pytest.raises(ValueError, match="ask_speed_cap must be > 0"):
        TrackingTask(ask_speed_cap=0.0)
