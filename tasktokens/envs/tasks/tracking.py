"""Tracking: follow a reference clip of the MotionLibrary (stage 1 of BFM pretraining, SPEC section 2).

Episodes start on a reference frame (reference-state initialisation), clips drawn by their recent
failure rate (plus a floor), so that hard clips come up more often, whatever their length: the
evaluation counts clips, and weighting by length as well left the 1.5-2 s kick and punch clips 1-2%
of the episodes each. The goal is the full-body reference at FUTURE_STEPS steps ahead: per body,
its target position relative to its current one and its target rotation relative to its current one
(tan-norm), in the heading frame.

Reward, DeepMimic-style: 0.5 exp(-100 mean |dp|^2) + 0.3 exp(-2 mean angle^2) + 0.1 exp(-0.5 mean
|dv|^2) + 0.1 exp(-0.1 mean |dw|^2) + 0.2 exp(-100 dz_root^2), over the 15 bodies. An episode
terminates when a body drifts more than 0.25 m from its reference, and is truncated when the clip
ends. Success (one window per episode): the episode reached its clip's end or the time limit.

Walk prompts (`walk_prompts`, set by distillation): that share of the episodes on locomotion clips
is conditioned by Direction's hand-made J.C. prompt (`walking_frames`, the same slots) fitted to the
clip, instead of by the clip's own future, so that the BFM learns what the tasks' prompts ask: the
direction and speed of the reference root's displacement over the next second, facing where it goes
(below STILL_SPEED: stand, facing the clip's heading then). The episode's flag is WALK_PROMPT, which
distillation's masker keeps unmasked.

The leash (`leash`, set by distillation): the reference is dragged along the ground so that the
pelvis never lags it horizontally by more than that many metres. A student rollout that drifts as a
whole goes on instead of ending on the drift rule (without it, distillation's episodes last a median
0.9 s, so the BFM never meets its own states of later seconds), while the expert that labels it never
sees a larger offset than the leash.

Resync (`resync`, set by distillation): an episode whose body drifts past `drift` goes on from the
library frame nearest its pose (`envs/pose_index.py`), the reference turned and shifted onto the
body, instead of ending; it ends only when even the nearest frame is that far, or on a fall. So the
student's rollouts last until it leaves the library's poses (twice as long as without it, under the
paper's noise), and the expert labels each state against a reference it was trained to track from
there (the leash keeps the clip, and with the drift bound widened past 0.25 m the expert's labels
degrade). Neither changed the falls of the students distilled with them: `pretraining/distill_v7`.

Ask prompts (`ask_prompts`, set by distillation): that share of the locomotion episodes is
conditioned by Direction's J.C. prompt for a goal drawn as Direction draws one (any direction; a
speed in ASK_SPEEDS, or a stop), not fitted to the clip; and every REMATCH_STEPS steps (and on a
resync) the reference moves to the library frame near the body whose next second travels as the
prompt asks (`PoseIndex.nearest` with `travel`: motion matching). Fitted prompts only ever ask what
the clip does; these ask what Direction asks of a walking state (turn and speed up at once, run at
6 m/s), and the expert labels the library's nearest way of doing it, so that the BFM learns to do
the closest thing it can instead of falling (the falls of `benchmarks/jc_falls.py`). With
`ask_speed_cap` the matcher looks for at most that speed while the prompt still asks its own: the
BFM learns to answer a faster ask with the fastest gait the cap allows (the run falls most).
"""

from __future__ import annotations

import numpy as np
import torch
from torchrl.data import Binary, Bounded, Composite, Unbounded

from tasktokens import keys
from tasktokens.envs.motion import MotionLibrary, is_locomotion
from tasktokens.envs.observations import heading
from tasktokens.envs.pose_index import TRAVEL_SECONDS, PoseIndex
from tasktokens.envs.priors import (
    CONDITIONABLE_BODIES,
    NEAR_STEPS,
    PELVIS,
    PELVIS_WALK_HEIGHT,
    Prior,
    PriorState,
    TargetFrames,
    as_float64,
    default_times,
    walking_frames,
    walking_path,
)
from tasktokens.envs.tasks.base import StepContext, Task
from tasktokens.envs.tasks.common import TASK_BODY_POS, head_and_pelvis, task_spec
from tasktokens.envs.tasks.direction import jc_slots

REF_ACTION = (keys.TASK, "ref_action")  # the PD-tracking action of the next reference frame (reference_action)
CLIP = (keys.TASK, "clip")  # the index of the clip each env's episode tracks (MotionLibrary.names)
WALK_PROMPT = (keys.TASK, "walk_prompt")  # the episode is conditioned by a fitted walking prompt (module doc)

FUTURE_STEPS = (1, 3, 10)
REFERENCE_OFFSETS = (0, *FUTURE_STEPS)  # steps ahead at which each step reads the reference
DRIFT = 0.25
WEIGHTS = {"pos": (0.5, 100.0), "rot": (0.3, 2.0), "lin_vel": (0.1, 0.5), "ang_vel": (0.1, 0.1), "height": (0.2, 100.0)}
FAILURE_FLOOR = 0.05  # every clip keeps some probability
FAILURE_DECAY = 0.99  # per finished episode of that clip
WALK_FIT_SECONDS = 1.0  # a walk prompt's speed and direction: the root's displacement over this long
STILL_SPEED = 0.2  # m/s: a slower displacement is prompted as standing still (Direction's speed 0)
ASK_SPEEDS = (0.0, 6.0)  # m/s: an ask prompt's speed is uniform in this range (Direction's reach 6) ...
ASK_STOP_PROB = 0.1  # ... or 0 with this probability
REMATCH_STEPS = 10  # an ask episode's reference moves to the best-matching frame this often
ASK_SLACK = 0.2  # pose-feature distance past the nearest frame's that a matched frame may lie (~5 cm per body)


def rotation_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) between rotation matrices a and b (..., 3, 3)."""
    cos = (np.einsum("...ij,...ij->...", a, b) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))

def _turned(v: np.ndarray, c: np.ndarray, s: np.ndarray, axis: int) -> np.ndarray:
    """`v` with its x and y components along `axis` turned about the vertical by the angle whose
    cosine and sine are c and s (broadcast against v without that axis); elementwise, because an
    einsum with the turn's matrices took four times as long in a resync rollout's profile."""
    x, y, z = (np.take(v, i, axis) for i in range(3))
    return np.stack((c * x - s * y, s * x + c * y, z), axis)


FAR_TARGET_TIME = (0.5, 2.0)  # s ahead: where pretraining puts the far (in-betweening) target


class TrackingTask(Task):
    """Follow MotionLibrary clips.

    Args:
        motion: the library (default: the shipped core set).
        drift: a body farther than this from its reference ends the episode (m).
        velocity_feedforward: the reference action leads the pose by (kv/kp) qdot_ref (see
            reference_action); False gives the plain pose target, for comparison.
        walk_prompts: the share of locomotion episodes conditioned by a fitted walking prompt
            (module doc); distillation sets it.
        leash: the most the pelvis may lag its reference horizontally before the reference is
            dragged after it (m; module doc); None: never dragged. Distillation sets it.
        resync: a drifted episode goes on from the library frame nearest its pose (module doc);
            distillation sets it. `resyncs` counts them per env since the env was made.
        ask_prompts: the share of locomotion episodes conditioned by a drawn Direction goal, their
            reference matched to it (module doc); distillation sets it. `switches` counts, per env,
            the matches that moved an episode to another clip.
        ask_speed_cap: the fastest travel (m/s) the ask matcher looks for (module doc); None: the ask's.
    Set `schedule = (clips, start_times)`, one per env, to start every episode of env i on
    clip clips[i] at start_times[i] (evaluation) instead of drawing them.
    """

    name = "tracking"

    def __init__(self, motion: MotionLibrary | None = None, drift: float = DRIFT,
                 velocity_feedforward: bool = True, walk_prompts: float = 0.0, leash: float | None = None,
                 resync: bool = False, ask_prompts: float = 0.0, ask_speed_cap: float | None = None) -> None:
        if not drift > 0:
            raise ValueError(f"drift must be > 0 m, got {drift}")
        if leash is not None and not leash > 0:
            raise ValueError(f"leash must be > 0 m or None, got {leash}")
        self.leash = leash
        self.resync = resync
        self.walk_prompts, self.ask_prompts, self.ask_speed_cap = walk_prompts, ask_prompts, ask_speed_cap
        self.check_prompt_settings()
        self.motion = motion
        self.drift = drift
        self.velocity_feedforward = velocity_feedforward
        self.schedule: tuple[np.ndarray, np.ndarray] | None = None  # fixed (clip, start time) per env

    def check_prompt_settings(self) -> None:
        """The prompt shares are probabilities of one draw per episode, so they must sum to at most 1;
        the ask matcher's speed cap must be a speed."""
        for name in ("walk_prompts", "ask_prompts"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {getattr(self, name)}")
        if self.walk_prompts + self.ask_prompts > 1.0:
            raise ValueError(f"walk_prompts + ask_prompts must be at most 1 (shares of the same episodes), got "
                             f"{self.walk_prompts} + {self.ask_prompts}")
        if self.ask_speed_cap is not None and not self.ask_speed_cap > 0:
            raise ValueError(f"ask_speed_cap must be > 0 m/s or None, got {self.ask_speed_cap}")

    def bind(self, env) -> None:
        super().bind(env)
        if self.motion is None:
            self.motion = env.motion if env.motion is not None else MotionLibrary()
        n = self.num_envs
        self.dt = env.control_dt
        self.head = env.body_index("head")
        self.clip = np.zeros(n, dtype=np.int64)
        self.start_time = np.zeros(n)
        self.lift = np.zeros(n)  # reference-state poses raised clear of the floor; the reference too
        self.anchor = np.zeros((n, 2))  # the ground shift of each env's reference (leash, resync)
        self.turn = np.zeros(n)  # the turn (rad) about the vertical of each env's reference (resync)
        self.resyncs = np.zeros(n, dtype=np.int64)
        self._pose_index: PoseIndex | None = None
        self.failure = np.full(self.motion.num_clips, 0.5)
        self.error = np.zeros(n)
        self.max_error = np.zeros(n)
        self._frames_key: tuple | None = None  # the step's clip frames, every offset
        self._clip_cache: dict = {}
        self._anchor_key: tuple | None = None  # ... and those turned and shifted by the anchors
        self._frames: dict = {}
        self.drifted = np.zeros(n, dtype=bool)
        self.clip_over = np.zeros(n, dtype=bool)
        self._lengths = self.motion.lengths.numpy()
        self._offset, self._scale = env.action_offset_scale()
        bias = env.model.actuator_biasprm  # position actuators: force = kp ctrl - kp q - kv qdot
        self._velocity_lead = bias[:, 2] / bias[:, 1] if self.velocity_feedforward else np.zeros(env.model.nu)
        self.label = np.zeros(n, dtype=np.int64)  # which of its clip's descriptions each env shows
        self._actuated = env.actuated_qpos()
        self.walk_prompt = np.zeros(n, dtype=bool)
        self.ask = np.zeros(n, dtype=bool)  # the episode is an ask prompt's (its walk_prompt is set too)
        self.ask_direction = np.zeros((n, 2))  # world frame, unit
        self.ask_speed = np.zeros(n)
        self.switches = np.zeros(n, dtype=np.int64)
        self._locomotion = np.array([is_locomotion(name) for name in self.motion.names])

    def observation_spec(self) -> Composite:
        spec = task_spec(self.num_envs, len(FUTURE_STEPS) * self.env.sim.num_bodies * 9)
        spec[REF_ACTION] = Unbounded((self.num_envs, self.env.model.nu))
        spec[CLIP] = Bounded(0, self.motion.num_clips - 1, (self.num_envs, 1), dtype=torch.int64)
        spec[WALK_PROMPT] = Binary(n=1, shape=(self.num_envs, 1), dtype=torch.bool)
        return spec

    def state_dict(self) -> dict:
        return {"failure": self.failure.copy(), "clips": list(self.motion.names)}

    def load_state_dict(self, state: dict) -> None:
        if state.get("clips") != self.motion.names:
            raise ValueError(f"the saved failure rates are of clips {state.get('clips')}, this env tracks "
                             f"{self.motion.names}")
        self.failure[:] = state["failure"]

    # ------------------------------------------------------------ episodes
    def clip_weights(self) -> np.ndarray:
        return self.failure + FAILURE_FLOOR

    def initial_states(self, env_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(env_ids)
        if self.schedule is not None:
            clip, times = torch.from_numpy(self.schedule[0][env_ids]), self.schedule[1][env_ids]
        else:
            clip = torch.multinomial(torch.from_numpy(self.clip_weights()), n, replacement=True, generator=self.generator)
            latest = self._lengths[clip.numpy()] - (max(FUTURE_STEPS) + 1) * self.dt
            times = self.rand(n) * np.maximum(latest, 0.0)
        qpos, qvel, lowest = (x.numpy() for x in self.motion.pose(clip, torch.from_numpy(times)))
        self.clip[env_ids], self.start_time[env_ids] = clip.numpy(), times
        counts = np.array([len(self.motion.labels[c]) for c in clip.numpy()])
        self.label[env_ids] = np.floor(self.rand(n) * counts).astype(np.int64)
        self.lift[env_ids] = -np.minimum(lowest, 0.0)
        qpos = qpos.copy()
        qpos[:, 2] += self.lift[env_ids]
        return qpos, qvel

    def reset(self, env_ids: np.ndarray, ctx: StepContext) -> None:
        self.error[env_ids] = 0.0
        self.drifted[env_ids] = False
        self.clip_over[env_ids] = False
        self.walk_prompt[env_ids] = False
        self.anchor[env_ids] = 0.0
        self.turn[env_ids] = 0.0
        self.ask[env_ids] = False
        if self.walk_prompts or self.ask_prompts:  # drawn only when asked, so that the default draws what it always drew
            coin = np.where(self._locomotion[self.clip[env_ids]], self.rand(len(env_ids)), np.inf)
            self.walk_prompt[env_ids] = coin < self.walk_prompts + self.ask_prompts
            self.ask[env_ids] = (coin >= self.walk_prompts) & self.walk_prompt[env_ids]
            if self.ask_prompts:
                self._draw_asks(env_ids)

    def _draw_asks(self, env_ids: np.ndarray) -> None:
        """Direction's goal for these envs: any direction, a speed in ASK_SPEEDS or a stop."""
        n = len(env_ids)
        angle = self.uniform(n, -np.pi, np.pi)
        self.ask_direction[env_ids] = np.stack((np.cos(angle), np.sin(angle)), -1)
        speed = self.uniform(n, *ASK_SPEEDS)
        self.ask_speed[env_ids] = np.where(self.rand(n) < ASK_STOP_PROB, 0.0, speed)

    def label_embeddings(self) -> torch.Tensor:
        """(N, 384): the embedding of the description each env's episode shows of its clip."""
        if not hasattr(self, "_label_table"):
            from tasktokens.envs.text import embed

            labels = self.motion.labels
            texts = sorted({t for clip_labels in labels for t in clip_labels})
            index = {t: i for i, t in enumerate(texts)}
            self._label_rows = np.zeros((len(labels), max(map(len, labels))), dtype=np.int64)
            for c, clip_labels in enumerate(labels):
                self._label_rows[c, : len(clip_labels)] = [index[t] for t in clip_labels]
            self._label_table = embed(texts)
        return self._label_table[torch.from_numpy(self._label_rows[self.clip, self.label])]

    def _reference(self, steps_ahead: int) -> dict[str, np.ndarray]:
        """The reference `steps_ahead` steps after now (held at the clip's end), from the frames
        looked up once per step (and after resets) for every offset the task uses, and turned and
        shifted once per change of the anchors (the leash, resync)."""
        key = (self.env.episode_step.tobytes(), self.clip.tobytes(), self.start_time.tobytes())
        if self._frames_key != key:
            offsets = np.array(REFERENCE_OFFSETS)
            self._clip_cache = self._clip_frames(
                self.start_time[None] + (self.env.episode_step[None] + offsets[:, None]) * self.dt)
            self._frames_key, self._anchor_key = key, None
        anchor_key = (self.anchor.tobytes(), self.turn.tobytes())
        if self._anchor_key != anchor_key:
            frames = self._anchored(self._clip_cache)
            self._frames = {k: {name: v[i] for name, v in frames.items()} for i, k in enumerate(REFERENCE_OFFSETS)}
            self._anchor_key = anchor_key
        return self._frames[steps_ahead]

    def references_at(self, times: np.ndarray) -> dict[str, np.ndarray]:
        """Each env's reference at `times` (K, N) seconds into its clip (held at the clip's end),
        lifted as its start pose was and shifted by the leash, as (K, N, ...) arrays from one
        MotionLibrary lookup."""
        return self._anchored(self._clip_frames(times))

    def _clip_frames(self, times: np.ndarray) -> dict[str, np.ndarray]:
        times = np.minimum(times, self._lengths[self.clip][None])
        k = len(times)
        ref = self.motion.body_frames(np.tile(self.clip, k), times.reshape(-1))
        ref["pos"][..., 2] += np.tile(self.lift, k)[:, None]
        return {name: v.reshape(k, self.num_envs, *v.shape[1:]) for name, v in ref.items()}

    def _anchored(self, ref: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """`ref` (..., N, bodies, ...) turned about the vertical by each env's `turn` and shifted by
        its `anchor` on the ground (the world origin as the pivot)."""
        if not (self.anchor.any() or self.turn.any()):
            return ref
        out = dict(ref)
        if self.turn.any():
            c, s = np.cos(self.turn)[:, None], np.sin(self.turn)[:, None]  # (N, 1): over the bodies
            for key in ("pos", "lin_vel", "ang_vel"):
                out[key] = _turned(ref[key], c, s, axis=-1)
            out["rot"] = _turned(ref["rot"], c[..., None], s[..., None], axis=-2)  # its rows: Rz @ rot
        else:
            out["pos"] = ref["pos"].copy()
        out["pos"][..., :2] += self.anchor[:, None, :]
        return out

    def _drag_reference(self, pelvis_xy: np.ndarray) -> None:
        """Move each anchor so that the pelvis is at most `leash` from its reference horizontally."""
        gap = pelvis_xy - self._reference(0)["pos"][:, 0, :2]
        distance = np.linalg.norm(gap, axis=-1)
        over = distance > self.leash
        self.anchor[over] += gap[over] * (1.0 - self.leash / distance[over])[:, None]

    def _resync_reference(self, env_ids: np.ndarray, b) -> None:
        """Put these envs' references on the library frame nearest their bodies' pose, now (the
        ask episodes' on the one that best matches their ask)."""
        asking = self.ask[env_ids]
        self._match_reference(env_ids[~asking], b)
        self._match_reference(env_ids[asking], b, asked=True)
        self.resyncs[env_ids] += 1

    def _match_reference(self, env_ids: np.ndarray, b, asked: bool = False) -> None:
        """Move these envs' references onto a library frame near their bodies' pose: the nearest,
        or with `asked` the locomotion frame whose next second travels most as their ask prompts do."""
        if not env_ids.size:
            return
        if self._pose_index is None:
            self._pose_index = PoseIndex(self.motion, self.dt, margin=(max(FUTURE_STEPS) + 1) * self.dt)
        pos, lin_vel, rot = b.pos[env_ids], b.lin_vel[env_ids], b.rot[env_ids]
        if asked:
            start = torch.from_numpy(heading(rot)).unsqueeze(-1)
            _, path = walking_path(start, torch.from_numpy(self.ask_direction[env_ids]),
                                   torch.full((len(env_ids), 1), TRAVEL_SECONDS, dtype=torch.float64))
            speed = self.ask_speed[env_ids] if self.ask_speed_cap is None else np.minimum(self.ask_speed[env_ids],
                                                                                          self.ask_speed_cap)
            travel = speed[:, None] * path[:, 0].numpy()
            match = self._pose_index.nearest(pos, lin_vel, rot, travel=travel, slack=ASK_SLACK, clips=self._locomotion)
            self.switches[env_ids] += match.clip != self.clip[env_ids]
        else:
            match = self._pose_index.nearest(pos, lin_vel, rot)
        self.clip[env_ids] = match.clip
        self.start_time[env_ids] = match.time - self.env.episode_step[env_ids] * self.dt
        self.turn[env_ids], self.anchor[env_ids] = match.turn, match.shift
        self.lift[env_ids] = 0.0
        counts = np.array([len(self.motion.labels[c]) for c in match.clip])
        self.label[env_ids] = np.minimum(self.label[env_ids], counts - 1)
        self.walk_prompt[env_ids] &= self._locomotion[match.clip]

    # ------------------------------------------------------------ per step
    def after_step(self, ctx: StepContext) -> None:
        b = ctx.bodies
        if self.leash is not None:
            self._drag_reference(b.pos[:, 0, :2])
        if self.ask.any():
            due = np.flatnonzero(self.ask & (self.env.episode_step % REMATCH_STEPS == 1) & ~ctx.fallen)
            self._match_reference(due, b, asked=True)
        dp = self._body_errors(b)
        if self.resync and (drifted := np.flatnonzero((dp.max(-1) > self.drift) & ~ctx.fallen)).size:
            self._resync_reference(drifted, b)
            dp = self._body_errors(b)
        ref = self._reference(0)
        self.error = dp.mean(-1)
        self.max_error = dp.max(-1)
        self.drifted = self.max_error > self.drift
        terms = {
            "pos": (dp**2).mean(-1),
            "rot": (rotation_angle(b.rot, ref["rot"]) ** 2).mean(-1),
            "lin_vel": (np.linalg.norm(b.lin_vel - ref["lin_vel"], axis=-1) ** 2).mean(-1),
            "ang_vel": (np.linalg.norm(b.ang_vel - ref["ang_vel"], axis=-1) ** 2).mean(-1),
            "height": (b.pos[:, 0, 2] - ref["pos"][:, 0, 2]) ** 2,
        }
        end = self.start_time + (self.env.episode_step + 1) * self.dt
        self.clip_over = end > self._lengths[self.clip]
        self.step_reward = sum(w * np.exp(-c * terms[k]) for k, (w, c) in WEIGHTS.items())

    def _body_errors(self, b) -> np.ndarray:
        """(N, bodies) distance of every body from its reference now (m)."""
        return np.linalg.norm(b.pos - self._reference(0)["pos"], axis=-1)

    def reward(self, ctx: StepContext) -> np.ndarray:
        return self.step_reward

    def terminated(self, ctx: StepContext) -> np.ndarray:
        return self.drifted.copy()

    def truncated(self, ctx: StepContext) -> np.ndarray:
        return self.clip_over & ~self.drifted

    def update(self, ctx: StepContext, ended: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        limit = self.env.max_episode_steps
        survived = self.clip_over | (limit is not None and (self.env.episode_step >= limit))
        survived = survived & ~self.drifted & ~ctx.fallen
        clips = self.clip[ended]
        np.add.at(self.failure, clips, (1 - FAILURE_DECAY) * (~survived[ended] - self.failure[clips]))
        return ended & survived, ended

    def reference_action(self) -> np.ndarray:
        """(N, nu): the action that makes each PD actuator track the reference one step ahead with
        velocity feed-forward, so a policy can act as a residual on it (outside [-1, 1] where the
        pose needs it). The target q_ref + (kv/kp) qdot_ref turns the actuator's force into
        kp (q_ref - q) + kv (qdot_ref - qdot); a target of q_ref alone lags by kv/kp = 0.1 s, which
        with the root held on the reference puts the run clip's feet 44 cm off (13 cm with the lead)."""
        ref = self._reference(1)
        dofs = self._actuated - 7
        target = ref["hinges"][:, dofs] + self._velocity_lead * ref["hinge_vel"][:, dofs]
        return (target - self._offset) / self._scale

    def prior(self, ctx: PriorState) -> Prior:
        """The reference clip's own future: every conditionable body and the root entry at t+1..t+10
        and at a far time U(0.5, 2) s ahead (held at the clip's end), all slots shown; distillation
        hides them at random (training/masking.py)."""
        n = self.num_envs
        frames = TargetFrames.hidden(n)
        dt = self.env.control_dt
        far = self.uniform(n, *FAR_TARGET_TIME)
        frames.time = default_times(n, dt=dt)
        frames.time[:, NEAR_STEPS] = as_float64(far)
        bodies = [self.env.body_index(b) for b in CONDITIONABLE_BODIES]
        now = self.start_time + self.env.episode_step * dt
        ref = {key: np.swapaxes(value, 0, 1) for key, value in self.references_at(now + frames.time.numpy().T).items()}
        frames.pos[:] = as_float64(ref["pos"][:, :, bodies])
        frames.rot[:] = as_float64(ref["rot"][:, :, bodies])
        frames.root_vel[:] = as_float64(ref["lin_vel"][:, :, 0])
        frames.root_yaw[:] = as_float64(np.arctan2(ref["rot"][:, :, 0, 1, 0], ref["rot"][:, :, 0, 0, 0]))
        frames.slots[:] = True
        frames.visible[:] = True
        if self.walk_prompt.any():
            frames = self._with_walk_prompts(frames, ctx, now)
        return Prior(frames, prompt_on=torch.ones(n, dtype=torch.bool), text=self.label_embeddings())

    def _with_walk_prompts(self, frames: TargetFrames, ctx: PriorState, now: np.ndarray) -> TargetFrames:
        """`frames` with the walk-prompt envs' replaced by Direction's prompt fitted to their clip (the
        ask episodes': for their ask)."""
        ahead = {name: value[0] for name, value in self.references_at((now + WALK_FIT_SECONDS)[None]).items()}
        shift = ahead["pos"][:, 0, :2] - self._reference(0)["pos"][:, 0, :2]  # from the step's cached reference
        speed = np.linalg.norm(shift, axis=-1) / WALK_FIT_SECONDS
        still = speed < STILL_SPEED
        travel = np.where(still, heading(ahead["rot"]), np.arctan2(shift[:, 1], shift[:, 0]))
        direction = np.stack((np.cos(travel), np.sin(travel)), -1)
        speed = np.where(still, 0.0, speed)
        asking = self.ask
        direction[asking], speed[asking] = self.ask_direction[asking], self.ask_speed[asking]
        travel[asking] = np.arctan2(self.ask_direction[asking, 1], self.ask_direction[asking, 0])
        walk = walking_frames(ctx, as_float64(direction), as_float64(speed), as_float64(travel),
                              self.dt, {PELVIS: PELVIS_WALK_HEIGHT})
        walk.slots[:] = jc_slots()
        walk.visible[:] = walk.slots.flatten(2).any(-1)
        flagged = torch.from_numpy(self.walk_prompt)
        for name in ("pos", "rot", "root_vel", "root_yaw", "slots", "visible", "time"):
            getattr(frames, name)[flagged] = getattr(walk, name)[flagged]
        return frames

    def observe(self, ctx: StepContext) -> dict:
        b = ctx.bodies
        n, nb = b.pos.shape[:2]
        parts = []
        for k in FUTURE_STEPS:
            ref = self._reference(k)
            rel_rot = np.swapaxes(b.rot, -1, -2) @ ref["rot"]
            parts += [ctx.to_heading_frame(ref["pos"] - b.pos), rel_rot[..., 0], rel_rot[..., 2]]
        goal = np.concatenate(parts, axis=-1).reshape(n, -1)
        return {
            keys.TASK_GOAL: goal.astype(np.float32),
            TASK_BODY_POS: head_and_pelvis(ctx, self.head),
            keys.TASK_ERROR: self.error.astype(np.float32)[:, None],
            REF_ACTION: self.reference_action().astype(np.float32),
            CLIP: self.clip[:, None].copy(),
            WALK_PROMPT: self.walk_prompt[:, None].copy(),
        }
