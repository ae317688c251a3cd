"""Prior tokens' raw inputs: sparse future targets (joint conditioning, J.C.) and text.

The sparse-target structure is the BFM's conditioning input (SPEC section 2); the same encoder
serves pretraining (targets from the MotionLibrary's future frames) and the hand-made priors of the
tasks (targets from their goals). Per env there are NUM_TARGETS target tokens: the near future
t+1..t+10 steps and one far target. Each token has, for each conditionable body, a translation slot
and a rotation slot, plus a root entry whose slots are the root velocity and heading, each slot
with a visibility bit, and the token's time offset. Everything is in the current heading frame:

    per body (6 x 18): target - current body position (3), target - current root position (3),
                       current^-1 * target rotation (tan-norm 6), heading-frame target rotation (6)
    root entry (5):    target root velocity (3), target heading relative to the current one (cos, sin)
    time (1):          seconds ahead

Features of hidden slots are zero. Keys (TensorDict, batch dims first):
("prior", "targets") (N, 11, 114) float, ("prior", "target_slots") (N, 11, 14) bool,
("prior", "target_mask") (N, 11) bool (token visible); ("prior", "text") (N, 384) float and
("prior", "text_mask") (N, 1) bool.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torchrl.data import Binary, Composite, Unbounded

from tasktokens import keys
from tasktokens.envs.rotations import quat_to_matrix, rotate_z, tan_norm
from tasktokens.envs.sim import BodyState

CONDITIONABLE_BODIES = ("pelvis", "head", "right_hand", "left_hand", "right_foot", "left_foot")
NEAR_STEPS = 10
NUM_TARGETS = NEAR_STEPS + 1
ENTRIES = len(CONDITIONABLE_BODIES) + 1  # bodies, then the root velocity/heading entry
BODY_FEATURES = 18
TARGET_FEATURES = len(CONDITIONABLE_BODIES) * BODY_FEATURES + 5 + 1
TEXT_FEATURES = 384  # all-MiniLM-L6-v2 sentence embeddings
PELVIS, HEAD, RIGHT_HAND = 0, 1, 2
ROOT = ENTRIES - 1
TRANSLATION, ROTATION = 0, 1

PRIOR = keys.PRIOR
TARGETS = (PRIOR, "targets")
TARGET_SLOTS = (PRIOR, "target_slots")
TARGET_MASK = (PRIOR, "target_mask")
TEXT = (PRIOR, "text")
TEXT_MASK = (PRIOR, "text_mask")


@dataclass
class PriorState:
    """The current state the targets are relative to: torch views of the env's kinematics."""

    bodies: BodyState
    heading: torch.Tensor  # (N,)

    def to_heading_frame(self, vectors: torch.Tensor) -> torch.Tensor:
        """World-frame vectors (N, ..., 3) turned into each env's heading frame."""
        return rotate_z(vectors, -self.heading)

    @staticmethod
    def of(env) -> "PriorState":
        """The current state of a HumanoidEnv."""
        from tasktokens.envs.observations import heading

        return PriorState(env.sim.bodies(), torch.from_numpy(heading(env.sim.body_arrays().rot)))


@dataclass
class TargetFrames:
    """Future targets in the world frame, per env (N) and target token (T); see the module doc."""

    pos: torch.Tensor  # (N, T, bodies, 3)
    rot: torch.Tensor  # (N, T, bodies, 3, 3)
    root_vel: torch.Tensor  # (N, T, 3)
    root_yaw: torch.Tensor  # (N, T)
    slots: torch.Tensor  # (N, T, ENTRIES, 2) bool: [translation, rotation] visible per entry
    visible: torch.Tensor  # (N, T) bool
    time: torch.Tensor  # (N, T) seconds ahead

    @staticmethod
    def hidden(n: int, dtype=torch.float64) -> "TargetFrames":
        """Every token hidden (the frames a task with no J.C. prior gives)."""
        b = len(CONDITIONABLE_BODIES)
        eye = torch.eye(3, dtype=dtype).expand(n, NUM_TARGETS, b, 3, 3).clone()
        return TargetFrames(
            pos=torch.zeros(n, NUM_TARGETS, b, 3, dtype=dtype), rot=eye,
            root_vel=torch.zeros(n, NUM_TARGETS, 3, dtype=dtype), root_yaw=torch.zeros(n, NUM_TARGETS, dtype=dtype),
            slots=torch.zeros(n, NUM_TARGETS, ENTRIES, 2, dtype=torch.bool),
            visible=torch.zeros(n, NUM_TARGETS, dtype=torch.bool),
            time=default_times(n, dtype),
        )


def default_times(n: int, dtype=torch.float64, dt: float = 1 / 30, far: float = 1.0) -> torch.Tensor:
    """Time offsets of the tokens: (1..10) * dt, then the far target at `far` seconds."""
    near = torch.arange(1, NEAR_STEPS + 1, dtype=dtype) * dt
    return torch.cat((near, torch.tensor([far], dtype=dtype))).expand(n, NUM_TARGETS).clone()


def prior_spec(batch: int | tuple[int, ...], device: torch.device | str | None = None) -> Composite:
    """The ("prior", ...) entries of a batch of envs; `.zero()` is every prior token hidden."""
    b = (batch,) if isinstance(batch, int) else tuple(batch)
    return Composite(
        {
            PRIOR: Composite(
                targets=Unbounded((*b, NUM_TARGETS, TARGET_FEATURES), device=device),
                target_slots=Binary(n=ENTRIES * 2, shape=(*b, NUM_TARGETS, ENTRIES * 2), dtype=torch.bool, device=device),
                target_mask=Binary(n=NUM_TARGETS, shape=(*b, NUM_TARGETS), dtype=torch.bool, device=device),
                text=Unbounded((*b, TEXT_FEATURES), device=device),
                text_mask=Binary(n=1, shape=(*b, 1), dtype=torch.bool, device=device),
                shape=b, device=device,
            )
        },
        shape=b, device=device,
    )


def feature_mask(slots: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
    """(..., T, TARGET_FEATURES) bool: which target features a token's slot bits (..., T,
    2 * ENTRIES) and visibility (..., T) keep. The one place that knows the feature layout: per
    body 6 translation then 12 rotation features, the root entry's 3 velocity then 2 heading
    features, and the time offset, kept wherever the token is visible."""
    s = slots.reshape(*slots.shape[:-1], ENTRIES, 2)
    bodies = len(CONDITIONABLE_BODIES)
    per_body = torch.cat((s[..., :bodies, :1].expand(*s.shape[:-2], bodies, 6),
                          s[..., :bodies, 1:].expand(*s.shape[:-2], bodies, 12)), -1)
    root = torch.cat((s[..., bodies, :1].expand(*s.shape[:-2], 3), s[..., bodies, 1:].expand(*s.shape[:-2], 2)), -1)
    return torch.cat((per_body.flatten(-2), root, visible.unsqueeze(-1)), -1) & visible.unsqueeze(-1)


def encode_targets(frames: TargetFrames, ctx: PriorState, bodies: list[int]) -> dict:
    """The ("prior", ...) target entries from world-frame frames and the current state.

    `bodies` are the indices of CONDITIONABLE_BODIES in the env's body tensors.
    """
    cur_pos = ctx.bodies.pos[:, bodies].unsqueeze(1)  # (N, 1, B, 3)
    cur_rot = quat_to_matrix(ctx.bodies.quat[:, bodies]).unsqueeze(1)
    root = ctx.bodies.pos[:, :1].unsqueeze(1)  # (N, 1, 1, 3)
    inv_heading = yaw_matrix(-ctx.heading).view(-1, 1, 1, 3, 3)  # world -> heading frame
    n, t = frames.pos.shape[:2]
    rel_body = ctx.to_heading_frame((frames.pos - cur_pos).reshape(n, -1, 3)).view(n, t, -1, 3)
    rel_root = ctx.to_heading_frame((frames.pos - root).reshape(n, -1, 3)).view(n, t, -1, 3)
    rot_rel = tan_norm(cur_rot.transpose(-1, -2) @ frames.rot)
    rot_heading = tan_norm(inv_heading @ frames.rot)
    translation = torch.cat((rel_body, rel_root), -1)
    rotation = torch.cat((rot_rel, rot_heading), -1)
    velocity = ctx.to_heading_frame(frames.root_vel)
    yaw = frames.root_yaw - ctx.heading.unsqueeze(-1)
    heading = torch.stack((torch.cos(yaw), torch.sin(yaw)), -1)
    features = torch.cat(
        (torch.cat((translation, rotation), -1).reshape(n, t, -1), velocity, heading, frames.time.unsqueeze(-1)), -1
    )
    visible = frames.visible
    slots = (frames.slots & visible[..., None, None]).reshape(n, t, -1)
    return {
        TARGETS: (features * feature_mask(slots, visible)).float(),
        TARGET_SLOTS: slots,
        TARGET_MASK: visible,
    }


def yaw_matrix(yaw: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of upright frames turned by yaw."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    zero, one = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack((torch.stack((c, -s, zero), -1), torch.stack((s, c, zero), -1),
                        torch.stack((zero, zero, one), -1)), -2)


def walking_frames(ctx: PriorState, direction: torch.Tensor, speed: torch.Tensor, facing: torch.Tensor,
                   dt: float, heights: dict[int, float], arc: bool = True) -> TargetFrames:
    """Targets of an upright walk at `speed` (N,) toward `direction` (N, 2), facing `facing` (N,)
    yaw, at the given heights per body slot; all slots hidden, for the caller to open.

    The facing turns from the current heading toward the target facing at TURN_RATE, then holds: a
    humanoid cannot turn round in the third of a second to the t+10 token, and a BFM prompted to
    falls. With `arc` (a walker that faces where it goes) the path bends the same way, from the
    current heading to the target direction, then goes straight; without it (Steering's walker, which
    may strafe) the path runs straight along the direction.
    """
    n = len(speed)
    frames = TargetFrames.hidden(n)
    frames.time = default_times(n, dt=dt)
    tau = frames.time  # (N, T)
    start = ctx.heading.unsqueeze(-1)
    yaw, path = walking_path(start, direction, tau, arc)
    shift = speed.view(n, 1, 1) * path  # (N, T, 2)
    root_xy = ctx.bodies.pos[:, 0, :2].unsqueeze(1)
    for slot, height in heights.items():
        frames.pos[:, :, slot, :2] = root_xy + shift
        frames.pos[:, :, slot, 2] = height
    face_yaw, _, _ = _turn_toward(start, facing.unsqueeze(-1), tau)
    frames.rot[:] = yaw_matrix(face_yaw).unsqueeze(2)
    frames.root_vel[..., :2] = speed.view(n, 1, 1) * torch.stack((torch.cos(yaw), torch.sin(yaw)), -1)
    frames.root_yaw[:] = face_yaw
    return frames


def walking_path(start: torch.Tensor, direction: torch.Tensor, tau: torch.Tensor,
                 arc: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """(heading (N, T), ground shift (N, T, 2) per m/s of speed) at times tau (N, T) of the walk
    `walking_frames` prompts from heading `start` (N, 1) toward `direction` (N, 2)."""
    travel = torch.atan2(direction[:, 1], direction[:, 0]).unsqueeze(-1)
    if arc:
        yaw, turning, side = _turn_toward(start, travel, tau)
        # The integral of the unit heading while it turns, then the straight line along the direction.
        bend = torch.stack((torch.sin(yaw) - torch.sin(start), torch.cos(start) - torch.cos(yaw)), -1)
        bend = bend * (side / TURN_RATE).unsqueeze(-1)
    else:
        yaw, turning, bend = travel.expand_as(tau), torch.zeros_like(tau), 0.0
    line = torch.stack((torch.cos(travel), torch.sin(travel)), -1) * (tau - turning).unsqueeze(-1)
    return yaw, bend + line


def _turn_toward(start: torch.Tensor, target: torch.Tensor, tau: torch.Tensor):
    """(yaw, seconds spent turning, side +-1) at times tau of a heading that turns from `start` the
    shorter way to `target` at TURN_RATE, then holds."""
    turn = torch.remainder(target - start + math.pi, 2 * math.pi) - math.pi
    turning = torch.minimum(tau, turn.abs() / TURN_RATE)
    return start + turn.sign() * TURN_RATE * turning, turning, turn.sign()


# Mean pelvis and head heights of our humanoid over the walk clip (tests/envs/test_priors.py).
PELVIS_WALK_HEIGHT = 0.86
HEAD_WALK_HEIGHT = 1.32
# rad/s: how fast the walking priors turn (40 deg/s). The turn clips turn 27-91 degrees in their
# fastest second. J.C.-only on Direction survives more 90-180 degree turns at 0.7 than at 1.0-2.5
# (scratch checks) or at once (benchmarks/jc_survival.py).
TURN_RATE = 0.7


@dataclass
class Prior:
    """What a task's prior gives: target frames, and optionally text shown where prompt_on (N,)
    is True: one `prompt` for all (a finite-state machine's text phase) or per-env embeddings
    `text` (N, 384) (a clip's own description in pretraining); `text_off` hides the text token."""

    frames: TargetFrames
    prompt: str | None = None
    prompt_on: torch.Tensor | None = None
    text: torch.Tensor | None = None
    text_off: bool = False  # no text at all, whatever the priors mode (Strike, as the reference)


def as_float64(array) -> torch.Tensor:
    """A task's numpy goal arrays as the float64 tensors the prior geometry works in."""
    return torch.as_tensor(array, dtype=torch.float64)


PRIOR_MODES = ("none", "jc", "text", "jc+text")


class Priors:
    """Computes the ("prior", ...) entries of an env every step, for a priors mode of make_env.

    "jc" fills the task's hand-made sparse targets (`task.prior`; Long Jump has none: hidden
    targets); "text" makes the text token visible with the task's `default_prompt` wherever no
    prior prompt overrides it and the prior does not turn text off (Strike's).
    """

    def __init__(self, env, mode: str) -> None:
        from tasktokens.envs.text import embed

        if mode not in PRIOR_MODES:
            raise ValueError(f"priors must be one of {PRIOR_MODES}, got {mode!r}")
        self.env = env
        self.joints = "jc" in mode
        self.text = "text" in mode
        self.bodies = [env.body_index(b) for b in CONDITIONABLE_BODIES]
        self._embed = embed
        self._default = embed([env.task.default_prompt])
        self._prompts: dict[str, torch.Tensor] = {}

    def __call__(self, step) -> dict:
        """The entries for the env's current state (`step`: the env's StepContext)."""
        ctx = PriorState(self.env.sim.bodies(), torch.from_numpy(step.heading))  # reuses its heading
        n = self.env.num_envs
        text = self._default.expand(n, -1)
        shown = torch.full((n, 1), self.text)
        prior = self.env.task.prior(ctx) if self.joints else None
        prior = prior if prior is not None else Prior(TargetFrames.hidden(n))
        if prior.prompt is not None or prior.text is not None:
            if prior.text is None and prior.prompt not in self._prompts:
                self._prompts[prior.prompt] = self._embed([prior.prompt])
            prompt = prior.text if prior.text is not None else self._prompts[prior.prompt]
            on = prior.prompt_on.unsqueeze(-1)
            text = torch.where(on, prompt, text)
            shown = shown | on
        if prior.text_off:
            shown = torch.zeros_like(shown)
        out = encode_targets(prior.frames, ctx, self.bodies)
        out[TEXT] = text * shown
        out[TEXT_MASK] = shown
        return out
