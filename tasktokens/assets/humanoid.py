"""Our MJCF humanoid, generated from a table: the DeepMimic "humanoid3d" skeleton in MuJoCo.

Skeleton facts (segment offsets, shapes, masses: 15 bodies, 45 kg) are the DeepMimic character's,
scaled to metres and turned from y-up to z-up; the MJCF itself is written here. Every spherical joint
is a hinge triplet about the body's x, y, z axes (intrinsic Euler angles, which is what MuJoCo's hinge
chain composes), knees and elbows are single hinges: 28 actuated DoF. Every body frame is aligned with the world at the
rest pose, so converting and mirroring motion data needs no per-body frame corrections.

PD control uses position actuators (kp on the actuator, kv = kp / 10), never joint stiffness, which
MuJoCo treats as a passive spring. Stability at 1/120 s needs armature of the order of kp * dt**2.
The gains and the limits the action scale is set from are an `Actuation`, chosen by name: they
decide how much torque one unit of action (and so one sigma of exploration noise) asks for.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

import mujoco

from tasktokens.names import DEFAULT_ACTUATION

TIMESTEP = 1.0 / 120.0
ARENA = "2M"  # per-simulation arena: MuJoCo's default (~16 MB here) made 512 envs reserve 8 GB, and a
# process reserving more than RAM cannot fork; a random-action rollout peaks near 70 kB
FRAME_SKIP = 4  # physics substeps per 30 Hz control step
# Armature = ARMATURE_FACTOR * kp * dt^2 per hinge. Factor 1 blew up 230 times in 64 envs x 600
# uniform-random-action steps, factor 2 never (benchmarks/physics_stability.py, RESULTS.md).
ARMATURE_FACTOR = 2.0
TRIPLET_SUFFIXES = ("_x", "_y", "_z")

X, Y, Z, NEG_Y = (1, 0, 0), (0, 1, 0), (0, 0, 1), (0, -1, 0)


@dataclass(frozen=True)
class Joint:
    name: str
    axis: tuple[float, float, float]
    range_deg: tuple[float, float]


@dataclass(frozen=True)
class Body:
    name: str
    parent: str | None
    pos: tuple[float, float, float]
    geom: str  # MJCF attributes of the body's one collision geom
    mass: float
    joints: tuple[Joint, ...] = ()


def _triplet(prefix: str, ranges: dict[str, tuple], order: str = "xyz") -> tuple[Joint, ...]:
    """A spherical joint as three hinges composed in `order` (intrinsic Euler angles)."""
    axes = {"x": X, "y": Y, "z": Z}
    return tuple(Joint(f"{prefix}_{a}", axes[a], ranges[a]) for a in order)


def _mirror_range(r: tuple[float, float]) -> tuple[float, float]:
    """Range of the hinge that mirrors a right-side x or z hinge on the left side (angle -> -angle)."""
    return (-r[1], -r[0])


# Right-side hinge ranges in degrees, (x, z, y) for hips/shoulders and (x, y, z) for ankles; they
# admit every frame of the core clips and their mirrors (tests/envs/test_motion.py checks it).
HIP = ((-100, 60), (-80, 80), (-150, 60))
ANKLE = ((-60, 60), (-80, 90), (-60, 60))
SHOULDER = ((-180, 60), (-120, 120), (-160, 160))


def _side(side: str, sign: float) -> tuple[Body, ...]:
    """One arm and one leg; sign is -1 for the right side (the humanoid faces +x, left is +y)."""

    def lat(r: tuple[float, float]) -> tuple[float, float]:
        return r if sign < 0 else _mirror_range(r)

    # Hips and shoulders put the twist (z, along the limb) in the middle of the chain: flexion
    # reaches 90 degrees in kicks and punches, where an x-y-z chain would hit gimbal lock.
    hip = _triplet(f"{side}_hip", {"x": lat(HIP[0]), "z": lat(HIP[1]), "y": HIP[2]}, "xzy")
    ankle = _triplet(f"{side}_ankle", {"x": lat(ANKLE[0]), "y": ANKLE[1], "z": lat(ANKLE[2])})
    shoulder = _triplet(f"{side}_shoulder", {"x": lat(SHOULDER[0]), "z": lat(SHOULDER[1]), "y": SHOULDER[2]}, "xzy")
    return (
        Body(f"{side}_upper_arm", "torso", (-0.02405, sign * 0.18311, 0.2435),
             'type="capsule" fromto="0 0 -0.05 0 0 -0.23" size="0.045"', 1.5, shoulder),
        Body(f"{side}_lower_arm", f"{side}_upper_arm", (0, 0, -0.274788),
             'type="capsule" fromto="0 0 -0.0525 0 0 -0.1875" size="0.04"', 1.0,
             (Joint(f"{side}_elbow", NEG_Y, (0, 170)),)),
        Body(f"{side}_hand", f"{side}_lower_arm", (0, 0, -0.258947), 'type="sphere" size="0.04"', 0.5),
        Body(f"{side}_thigh", "pelvis", (0, sign * 0.084887, 0),
             'type="capsule" fromto="0 0 -0.06 0 0 -0.36" size="0.055"', 4.5, hip),
        Body(f"{side}_shin", f"{side}_thigh", (0, 0, -0.421546),
             'type="capsule" fromto="0 0 -0.045 0 0 -0.355" size="0.05"', 3.0,
             (Joint(f"{side}_knee", NEG_Y, (-160, 20)),)),
        Body(f"{side}_foot", f"{side}_shin", (0, 0, -0.40987),
             'type="box" pos="0.045 0 -0.0225" size="0.0885 0.045 0.0275"', 1.0, ankle),
    )


BODIES: tuple[Body, ...] = (
    Body("pelvis", None, (0, 0, 0), 'type="sphere" pos="0 0 0.07" size="0.09"', 6.0),
    Body("torso", "pelvis", (0, 0, 0.236151), 'type="sphere" pos="0 0 0.12" size="0.11"', 14.0,
         _triplet("abdomen", {"x": (-60, 60), "y": (-60, 90), "z": (-60, 60)})),
    Body("head", "torso", (0, 0, 0.223894), 'type="sphere" pos="0 0 0.175" size="0.1025"', 2.0,
         _triplet("neck", {"x": (-60, 60), "y": (-60, 90), "z": (-90, 90)})),
    *_side("right", -1.0),
    *_side("left", 1.0),
)


def joint_group(name: str) -> str:
    """The group a hinge's gain belongs to: its name without side and axis ("left_hip_x" -> "hip")."""
    base = name.removeprefix("right_").removeprefix("left_")
    return base[:-2] if base.endswith(TRIPLET_SUFFIXES) else base


# Torque limit per joint group (N m): DeepMimic's, half its gain. A property of the body, which
# every actuation keeps, so that a softer actuation changes what an action asks, not the strength.
TORQUE_LIMIT = {"abdomen": 500, "neck": 50, "shoulder": 200, "elbow": 150, "hip": 250, "knee": 250, "ankle": 200}


@dataclass(frozen=True)
class Actuation:
    """How an action becomes torque: the PD gain of each joint group, and the right-side hinge
    limits (degrees) the action scale is set from (None: the joints' own ranges). Exploration noise
    is drawn in action units, so this decides what a policy's sigma means in N m."""

    name: str
    kp: Mapping[str, float]
    scale_limits_deg: Mapping[str, tuple[float, float]] | None = None

    def scale_limits(self, joint: str) -> tuple[float, float] | None:
        """The limits (rad) `hinge_offset_scale` takes for `joint`, or None for the joint's own range.
        Left hinges take the right one's: mirroring flips an x or z range's sign, not its reach."""
        if self.scale_limits_deg is None:
            return None
        lo, hi = self.scale_limits_deg[joint.replace("left_", "right_", 1)]
        if joint.startswith("left_") and joint.endswith(("_x", "_z")):
            lo, hi = -hi, -lo
        return math.radians(lo), math.radians(hi)


# DeepMimic's gains on the joints' own ranges: what every checkpoint so far was trained on.
DEEPMIMIC = Actuation("deepmimic", {"abdomen": 1000, "neck": 100, "shoulder": 400, "elbow": 300,
                                    "hip": 500, "knee": 500, "ankle": 400})
# AMP's humanoid's gains (IsaacGymEnvs amp_humanoid.xml, the same skeleton, whose controllers train
# under exp(-2.9)), with the action scale set from what the motion set reaches (motions_v2 and its
# mirrors, rounded out to 5 degrees; a test checks every frame) rather than the wider joint limits:
# one unit of action then asks 0.7-1.7x AMP's torque (legs 1.0-1.7x), against 1.7-4.0x (benchmarks/action_torque.py).
AMP = Actuation("amp", {"abdomen": 600, "neck": 50, "shoulder": 200, "elbow": 150, "hip": 300, "knee": 300,
                        "ankle": 200},
                {"abdomen_x": (-45, 45), "abdomen_y": (-20, 70), "abdomen_z": (-35, 35),
                 "neck_x": (-45, 45), "neck_y": (-45, 55), "neck_z": (-75, 75),
                 "right_shoulder_x": (-150, 15), "right_shoulder_z": (-75, 75), "right_shoulder_y": (-120, 110),
                 "right_elbow": (0, 140),
                 "right_hip_x": (-80, 65), "right_hip_z": (-60, 60), "right_hip_y": (-145, 30),
                 "right_knee": (-160, 15),
                 "right_ankle_x": (-40, 50), "right_ankle_y": (-65, 55), "right_ankle_z": (-40, 55)})
ACTUATIONS: dict[str, Actuation] = {a.name: a for a in (DEEPMIMIC, AMP)}  # names.ACTUATION_NAMES's order


def get_actuation(name: str) -> Actuation:
    """The actuation called `name`; an unknown name is refused with the known ones."""
    if name not in ACTUATIONS:
        raise ValueError(f"unknown actuation {name!r}; known: {sorted(ACTUATIONS)}")
    return ACTUATIONS[name]


_CHILDREN: dict[str, list[Body]] = {b.parent: [c for c in BODIES if c.parent == b.parent] for b in BODIES[1:]}


def _tree_order(body: Body) -> list[str]:
    """Body names depth-first, which is the order MuJoCo numbers the bodies in."""
    return [body.name] + [n for child in _CHILDREN.get(body.name, []) for n in _tree_order(child)]


# MuJoCo's body order, the order of every (N, bodies, ...) array (it differs from BODIES': the arms
# hang from the torso, so they come before the legs)
BODY_NAMES: tuple[str, ...] = tuple(_tree_order(BODIES[0]))
FOOT_BODIES: tuple[str, ...] = ("right_foot", "left_foot")
FOOT_GEOMS: tuple[str, ...] = FOOT_BODIES  # each body's geom carries the body's name
FLOOR_GEOM = "floor"
STAND_HEIGHT = 0.89  # pelvis height with straight legs and the soles on the floor


def _fmt(v: tuple[float, ...]) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def _body_xml(body: Body, indent: int, armature_factor: float, actuation: Actuation) -> str:
    pad = "  " * indent
    lines = [f'{pad}<body name="{body.name}" pos="{_fmt(body.pos)}">']
    if body.parent is None:
        lines.append(f'{pad}  <freejoint name="root"/>')
    for j in body.joints:
        armature = armature_factor * actuation.kp[joint_group(j.name)] * TIMESTEP**2
        lines.append(
            f'{pad}  <joint name="{j.name}" type="hinge" axis="{_fmt(j.axis)}" range="{_fmt(tuple(math.radians(a) for a in j.range_deg))}" '
            f'armature="{armature:.5g}"/>'
        )
    lines.append(f'{pad}  <geom name="{body.name}" {body.geom} mass="{body.mass:g}"/>')
    for child in _CHILDREN.get(body.name, []):
        lines.append(_body_xml(child, indent + 1, armature_factor, actuation))
    lines.append(f"{pad}</body>")
    return "\n".join(lines)


def _actuator_xml(joint: Joint, actuation: Actuation) -> str:
    kp, limit = actuation.kp[joint_group(joint.name)], TORQUE_LIMIT[joint_group(joint.name)]
    return (f'    <position name="{joint.name}" joint="{joint.name}" kp="{kp:g}" kv="{kp / 10:g}" '
            f'forcerange="{-limit:g} {limit:g}" ctrllimited="false"/>')


def humanoid_xml(armature_factor: float = ARMATURE_FACTOR, actuation: str = DEFAULT_ACTUATION) -> str:
    """The humanoid MJCF as text: floor, light, a tracking camera, 15 bodies, 28 position actuators
    with the gains of `actuation` (a name of ACTUATIONS).

    Sensors give every body's world linear then angular velocity at its frame origin, so that
    batched stepping returns them without a Python loop.
    """
    act = get_actuation(actuation)
    by_name = {b.name: b for b in BODIES}
    actuators = "\n".join(  # in MuJoCo's joint order, so action i drives hinge qpos[7 + i]
        _actuator_xml(j, act) for name in BODY_NAMES for j in by_name[name].joints
    )
    sensors = "\n".join(
        f'    <{kind} name="{name}_{kind}" objtype="xbody" objname="{name}"/>'
        for kind in ("framelinvel", "frameangvel")
        for name in BODY_NAMES
    )
    root = _body_xml(BODIES[0], 2, armature_factor, act).replace(
        '<body name="pelvis" pos="0 0 0">', f'<body name="pelvis" pos="0 0 {STAND_HEIGHT:g}">', 1
    )
    return f"""<mujoco model="tasktokens_humanoid">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP!r}" integrator="implicitfast"/>
  <size memory="{ARENA}"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".25 .3 .35" rgb2=".35 .4 .45" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>
  <default>
    <geom rgba="0.85 0.6 0.45 1" condim="3" friction="1 0.005 0.0001"/>
  </default>
  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="{FLOOR_GEOM}" type="plane" size="0 0 0.05" material="grid"/>
    <camera name="track" mode="trackcom" pos="0 -4 1.5" xyaxes="1 0 0 0 0.35 1"/>
{root}
  </worldbody>
  <actuator>
{actuators}
  </actuator>
  <sensor>
{sensors}
  </sensor>
</mujoco>
"""


def humanoid_spec(actuation: str = DEFAULT_ACTUATION) -> mujoco.MjSpec:
    """An editable spec of the humanoid, for tasks that add bodies (a box, markers) to the scene."""
    return mujoco.MjSpec.from_string(humanoid_xml(actuation=actuation))


@lru_cache(maxsize=len(ACTUATIONS))
def _compiled(actuation: str) -> mujoco.MjModel:
    return humanoid_spec(actuation).compile()


def humanoid_model(actuation: str = DEFAULT_ACTUATION) -> mujoco.MjModel:
    """A fresh copy of the compiled humanoid (the compile is cached, copies are cheap)."""
    return copy.copy(_compiled(actuation))


def action_offset_scale(model: mujoco.MjModel, actuation: str = DEFAULT_ACTUATION) -> tuple[list[float], list[float]]:
    """PD target = offset + scale * action, per actuated hinge (ASE/MaskedMimic convention), from
    the limits `actuation` names for each hinge (the joint's range unless it names others).

    Triplet hinges: offset 0, scale min(1.2 * max|limit|, pi). Single hinges (knees, elbows):
    offset the middle of the range, scale 0.7 * its width.
    """
    act = get_actuation(actuation)
    pairs = []
    for j in model.actuator_trnid[:, 0]:
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        pairs.append(hinge_offset_scale(name, *(act.scale_limits(name) or model.jnt_range[j])))
    return [o for o, _ in pairs], [s for _, s in pairs]


def hinge_offset_scale(name: str, lo: float, hi: float) -> tuple[float, float]:
    """One hinge's (offset, scale) by the rule of `action_offset_scale`, from its limits (rad)."""
    if name.endswith(TRIPLET_SUFFIXES):
        return 0.0, min(1.2 * max(abs(lo), abs(hi)), math.pi)
    return 0.5 * (lo + hi), 0.7 * (hi - lo)


if __name__ == "__main__":
    print(humanoid_xml())
