"""Build motion set v2: the real DeepMimic clips (core set + get-ups, crawl, roll, dances,
acrobatics) and labelled synthetic clips that branch from shared states.

    pip install -e ".[convert]"
    python -m tasktokens.envs.motion_build --out tasktokens/data/motions_v2

The synthetic clips (`motion_synth`) are built from the real walk, walk_forward, turn and run
cycles: constant warps, walk/run blends that fill the 1.5-3 m/s gap, speed ramps, transitions
(walk <-> run, walk <-> stand), a stand and its starts and stops, and arcs of several radii. Most
of them begin with the same seconds of standing or of the 1 m/s walk and then diverge, so that one
state has several futures. Mirrors (the other side) are added by MotionLibrary at load.
Each synthetic clip's entry in clips.json says `"synthetic": true` and holds its recipe.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import torch

from tasktokens.assets.humanoid import FOOT_BODIES, humanoid_model
from tasktokens.envs.motion import lowest_foot_point
from tasktokens.envs.motion_convert import CLIPS, FPS, convert_all
from tasktokens.envs.motion_synth import GaitCycle, Recipe, StandPose, extract_cycle, synthesize
from tasktokens.envs.rotations import quat_yaw, rotate_z
from tasktokens.envs.sim import BatchedSim

# The real clips v2 adds to the core set (DeepMimic, in pybullet 3.2.7). Left out: dance_a, whose
# right shoulder winds 247 degrees past its range through gimbal lock.
EXTRA_CLIPS: dict[str, str] = {
    "getup_facedown": "humanoid3d_getup_facedown.txt",
    "getup_faceup": "humanoid3d_getup_faceup.txt",
    "crawl": "humanoid3d_crawl.txt",
    "roll": "humanoid3d_roll.txt",
    "dance_b": "humanoid3d_dance_b.txt",
    "backflip": "humanoid3d_backflip.txt",
    "cartwheel": "humanoid3d_cartwheel.txt",
}
EXTRA_LABELS: dict[str, list[str]] = {
    "getup_facedown": ["a person gets up from lying face down", "someone stands up from the ground"],
    "getup_faceup": ["a person gets up from lying on its back", "someone stands up from the ground"],
    "crawl": ["a person crawls on hands and knees", "someone crawls forward"],
    "roll": ["a person rolls forward on the ground", "someone does a forward roll"],
    "dance_b": ["a person dances", "someone dances in place"],
    "backflip": ["a person does a backflip", "someone flips backwards"],
    "cartwheel": ["a person does a cartwheel", "someone turns a cartwheel"],
}
# Cycles the synthetic clips are made of; the straight ones are straightened (their small
# per-cycle drift removed) so that an arc's radius is the one asked.
# turn_right0 is left out: its recorded loop does not close (a hinge jumps 0.91 rad at the seam)
# and turn_left0's mirror turns right.
CYCLES: dict[str, bool] = {"walk": True, "walk_forward": True, "run": True, "turn_left0": False}
# Clips dropped from the set because the stage-1 expert could not track them after training, with
# the figures that decided it (filled in from `tasktokens eval-tracking` of the v2 expert).
DROPPED: dict[str, str] = {}

WALK = "a person walks forward"
RUN = "a person runs forward"
STAND = "a person stands still"


def _recipes() -> list[Recipe]:
    """The synthetic clips. Times in s; `start` is the shared prefix before a branch diverges."""
    out: list[Recipe] = []
    for rate in (0.7, 0.85, 1.15, 1.3, 1.5):
        label = "a person walks slowly" if rate < 1 else "a person walks fast"
        out.append(Recipe(f"walk_x{rate:g}", ("walk",), 6.0, (label, WALK), rate=((0, rate),)))
    for rate in (0.7, 1.3):
        out.append(Recipe(f"walk_forward_x{rate:g}", ("walk_forward",), 6.0,
                          ("a person walks slowly" if rate < 1 else "a person walks fast", WALK), rate=((0, rate),)))
    for rate in (0.75, 1.3):  # their mirrors turn right
        out.append(Recipe(f"turn_left0_x{rate:g}", ("turn_left0",), 6.0, ("a person walks and turns left",),
                          rate=((0, rate),)))
    for rate in (0.85, 1.2):
        out.append(Recipe(f"run_x{rate:g}", ("run",), 6.0, (RUN, "someone is jogging"), rate=((0, rate),)))
    for blend in (0.25, 0.5, 0.75):  # the 1.5-3 m/s gap: walk/run cycles blended at equal phase
        out.append(Recipe(f"jog_b{blend:g}", ("walk_forward", "run"), 6.0, ("a person jogs forward", "someone is jogging"),
                          blend=((0, blend),)))
    # From the 1 m/s walk: two shared seconds, then one of several futures.
    start = 2.0
    branch = {
        "faster": dict(rate=((start, 1.0), (start + 1.5, 1.5)), labels=("a person speeds up while walking",)),
        "slower": dict(rate=((start, 1.0), (start + 1.5, 0.7)), labels=("a person slows down while walking",)),
        "stop": dict(rate=((start, 1.0), (start + 1.0, 0.5)), stand=((start, 0.0), (start + 1.2, 1.0)),
                     labels=("a person walks and stops", STAND)),
        "jog": dict(blend=((start, 0.0), (start + 1.5, 0.5)), labels=("a person starts jogging", "a person jogs forward")),
        "run": dict(blend=((start, 0.0), (start + 1.5, 1.0)), labels=("a person starts running", RUN)),
        **{f"arc{r}": dict(curvature=((start, 0.0), (start + 1.0, 1.0 / r)),
                           labels=("a person walks in a curve to the left", "a person walks and turns left"))
           for r in (2, 4, 8)},
        # Speeding up while bending into an arc: Direction asks both at once from the walk (a new goal
        # turns and is faster), and without clips that do it a BFM that follows its prompt falls there
        # (`benchmarks/jc_falls.py`: turned 2 rad at twice its speed).
        **{f"faster_arc{r}": dict(rate=((start, 1.0), (start + 1.5, 1.5)), curvature=((start, 0.0), (start + 1.0, 1.0 / r)),
                                  labels=("a person speeds up while walking", "a person walks in a curve to the left"))
           for r in (2, 4)},
    }
    for future, spec in branch.items():
        labels = spec.pop("labels")
        out.append(Recipe(f"walk_then_{future}", ("walk_forward", "run"), 6.0, labels, **spec))
    # From standing: one shared second, then one of several futures. The gait starts at its
    # mid-stance (`mid_stance`), blended in over 0.3 s while its rate rises from 0.
    start = 1.0
    rise = dict(stand=((start, 1.0), (start + 0.3, 0.0)), rate=((start, 0.0), (start + 1.0, 1.0)), start_phase=None)
    starts = {
        "still": dict(stand=((0, 1.0),), rate=((0, 0.0),), labels=(STAND, "someone stands and waits")),
        "walk": dict(**rise, labels=("a person starts walking", WALK)),
        "walk_slow": dict(rise, rate=((start, 0.0), (start + 1.0, 0.7)), labels=("a person starts walking slowly",)),
        "arc4": dict(**rise, curvature=((start + 1.0, 0.0), (start + 2.0, 0.25)),
                     labels=("a person starts walking and turns left",)),
        "jog": dict(**rise, blend=((start + 1.0, 0.0), (start + 2.5, 0.5)), labels=("a person starts jogging",)),
    }
    for future, spec in starts.items():
        labels = spec.pop("labels")
        out.append(Recipe(f"stand_then_{future}", ("walk_forward", "run"), 5.0, labels, **spec))
    # From the run: two shared seconds, then one of several futures (blend 1 is the run itself).
    start = 2.0
    runs = {
        "walk": dict(blend=((start, 1.0), (start + 1.5, 0.0)), labels=("a person stops running and walks",)),
        "jog": dict(blend=((start, 1.0), (start + 1.5, 0.5)), labels=("a person slows down to a jog",)),
        "arc6": dict(blend=((0, 1.0),), curvature=((start, 0.0), (start + 1.0, 1.0 / 6)),
                     labels=("a person runs in a curve to the left",)),
        "stop": dict(blend=((start, 1.0), (start + 1.5, 0.0)), rate=((start + 1.5, 1.0), (start + 2.5, 0.5)),
                     stand=((start + 1.5, 0.0), (start + 2.7, 1.0)), labels=("a person stops running", STAND)),
    }
    for future, spec in runs.items():
        labels = spec.pop("labels")
        spec.setdefault("blend", ((0, 1.0),))
        out.append(Recipe(f"run_then_{future}", ("walk_forward", "run"), 6.0, labels, **spec))
    # Ramps: the rate (or the gait) changing smoothly through the clip.
    out += [
        Recipe("walk_ramp_up", ("walk",), 6.0, ("a person speeds up while walking",), rate=((0.5, 0.7), (5.5, 1.5))),
        Recipe("walk_ramp_down", ("walk",), 6.0, ("a person slows down while walking",), rate=((0.5, 1.5), (5.5, 0.7))),
        Recipe("walk_to_run_ramp", ("walk_forward", "run"), 7.0, ("a person speeds up from a walk to a run",),
               blend=((0.5, 0.0), (6.5, 1.0))),
        Recipe("run_to_walk_ramp", ("walk_forward", "run"), 7.0, ("a person slows down from a run to a walk",),
               blend=((0.5, 1.0), (6.5, 0.0))),
    ]
    return out


RECIPES: tuple[Recipe, ...] = tuple(_recipes())


def joint_names(model: mujoco.MjModel) -> list[str]:
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(1, model.njnt)]


def posed(model: mujoco.MjModel, qpos: np.ndarray) -> BatchedSim:
    """A simulation per frame, at rest in that frame's pose: its forward kinematics."""
    sim = BatchedSim(model, len(qpos), persistent=False)
    sim.set_state(np.arange(len(qpos)), qpos, np.zeros((len(qpos), model.nv)))
    return sim


def kinematics(model: mujoco.MjModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: the right foot's distance ahead of the pelvis in the root's heading frame, and
    the lowest foot point (m)."""
    sim = posed(model, qpos)
    pos = sim.bodies().pos
    foot = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "right_foot") - 1
    yaw = quat_yaw(torch.from_numpy(qpos[:, 3:7]))
    ahead = rotate_z(pos[:, foot] - pos[:, 0], -yaw)[:, 0].numpy()
    return ahead, lowest_foot_point(sim)


def gait_cycles(model: mujoco.MjModel, real: dict[str, np.ndarray]) -> dict[str, GaitCycle]:
    """The cycles the recipes use, each with the lowest foot point of its own closed poses: the
    closure moves the poses near the seam (up to 22 deg on a hinge of the run), so the recorded
    clip's foot heights there no longer belong to them, and grounding to those raised the run's
    root by up to 9 cm over two frames once per cycle."""
    cycles = {}
    for name, straighten in CYCLES.items():
        qpos = real[name].astype(np.float64)
        ahead, lowest = kinematics(model, qpos)
        cycle = extract_cycle(name, qpos, FPS, ahead, lowest)
        if straighten:
            cycle.turn = 0.0
        cycle.lowest = cycle_lowest(model, cycle)
        cycles[name] = cycle
    return cycles


def cycle_poses(cycle: GaitCycle) -> np.ndarray:
    """qpos of each of the cycle's poses, root at the origin, heading +x."""
    n = len(cycle.height)
    return np.concatenate([np.zeros((n, 2)), cycle.height[:, None], cycle.local_quat, cycle.hinges], axis=1)


def cycle_lowest(model: mujoco.MjModel, cycle: GaitCycle) -> np.ndarray:
    """The lowest foot point of each of the cycle's poses."""
    return kinematics(model, cycle_poses(cycle))[1]


def mid_stance(model: mujoco.MjModel, cycle: GaitCycle) -> float:
    """The cycle's phase whose feet are nearest under the pelvis (the swing foot passing the
    standing one): where a start from the stand joins the gait. Blended from the stand into any
    other phase, the stance foot slides (up to 0.5 m/s while the blend moves it relative to the
    pelvis), and no expert tracked those starts."""
    feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f) - 1 for f in FOOT_BODIES]
    pos = posed(model, cycle_poses(cycle)).bodies().pos.numpy()
    ahead = pos[:, feet, 0] - pos[:, :1, 0]  # (n, 2): each foot's distance ahead of the pelvis
    return float(np.argmin((ahead ** 2).sum(1)) / len(pos))


def stand_pose(model: mujoco.MjModel, walk: GaitCycle) -> StandPose:
    """Legs straight under the hips, the walk's mean torso, neck and arms, feet on the floor."""
    names = joint_names(model)
    hinges = walk.hinges.mean(0).copy()
    for i, name in enumerate(names):
        if "hip" in name or "knee" in name or "ankle" in name:
            hinges[i] = 0.0
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    qpos = np.concatenate([[0.0, 0.0, 1.0], quat, hinges])[None]
    _, lowest = kinematics(model, qpos)
    return StandPose(hinges=hinges, height=float(1.0 - lowest[0]), local_quat=quat, lowest=0.0)


def grounded(model: mujoco.MjModel, qpos: np.ndarray, lowest_target: np.ndarray) -> np.ndarray:
    """qpos with each frame's root height moved so that its lowest foot point is `lowest_target`."""
    _, lowest = kinematics(model, qpos)
    out = qpos.copy()
    out[:, 2] += lowest_target - lowest
    return out


def build(real: dict[str, np.ndarray], recipes: tuple[Recipe, ...] = RECIPES) -> dict[str, np.ndarray]:
    """The synthetic clips' qpos (float64), by name, from the real clips' arrays."""
    model = humanoid_model()
    cycles = gait_cycles(model, real)
    stand = stand_pose(model, cycles["walk"])
    out = {}
    for recipe in recipes:
        if recipe.start_phase is None:
            recipe = replace(recipe, start_phase=mid_stance(model, cycles[recipe.gaits[0]]))
        qpos, lowest = synthesize(recipe, cycles, stand, FPS)
        out[recipe.name] = grounded(model, qpos, lowest)
    return out


def shared_futures(clips: dict[str, np.ndarray], prefix: float, horizon: float = 3.0,
                   tolerance: float = 0.3) -> int:
    """How many distinct futures the clips and their mirrors hold after a shared prefix: the
    number of groups of clips whose root positions `horizon` s after `prefix` lie more than
    `tolerance` m apart (greedy grouping in a fixed order, in the frame of the travel over the
    prefix)."""
    ends = []
    for qpos in clips.values():
        a = int(round(prefix * FPS))
        b = a + int(round(horizon * FPS))
        if b >= len(qpos):
            continue
        travel = qpos[a, :2] - qpos[0, :2]  # the travel over the shared prefix (standing: none)
        yaw = np.arctan2(travel[1], travel[0]) if np.linalg.norm(travel) > 0.05 else \
            float(quat_yaw(torch.from_numpy(qpos[a, 3:7])))
        delta = np.append(qpos[b, :2] - qpos[a, :2], 0.0)
        end = rotate_z(torch.from_numpy(delta), torch.tensor(-yaw)).numpy()[:2]
        ends += [end, end * np.array([1.0, -1.0])]  # the clip and its mirror
    groups: list[np.ndarray] = []
    for end in sorted(ends, key=lambda e: (round(float(e[0]), 3), round(float(e[1]), 3))):
        if all(np.linalg.norm(end - g) > tolerance for g in groups):
            groups.append(end)
    return len(groups)


def write_set(out_dir: Path, motions_dir: Path) -> dict:
    """Convert the real clips, synthesise the others, write clips.npz, clips.json, labels.json."""
    out_dir.mkdir(parents=True, exist_ok=True)
    model = humanoid_model()
    meta = convert_all(motions_dir, out_dir, {**CLIPS, **EXTRA_CLIPS})
    with np.load(out_dir / "clips.npz") as f:
        real = {k: f[k] for k in f.files}
    core_labels = json.loads((Path(__file__).parents[1] / "data" / "motions" / "labels.json").read_text())
    labels = {name: core_labels.get(name) or EXTRA_LABELS[name] for name in real}
    synthetic = build(real)
    for recipe in RECIPES:
        meta[recipe.name] = {"synthetic": True, "recipe": recipe.to_json(), "loop": False,
                             "frames": int(len(synthetic[recipe.name]))}
        labels[recipe.name] = list(recipe.labels)
    for name in DROPPED:
        meta.pop(name)
        labels.pop(name)
    arrays = {**real, **{k: v.astype(np.float32) for k, v in synthetic.items()}}
    arrays = {k: v for k, v in arrays.items() if k in meta}
    np.savez_compressed(out_dir / "clips.npz", **arrays)
    report = {
        "real_clips": len([m for m in meta.values() if not m.get("synthetic")]),
        "synthetic_clips": len([m for m in meta.values() if m.get("synthetic")]),
        "dropped": DROPPED,
        "futures_after_the_shared_walk": shared_futures({k: synthetic[k] for k in synthetic if k.startswith("walk_then_")}, 2.0),
        "futures_after_the_shared_stand": shared_futures({k: synthetic[k] for k in synthetic if k.startswith("stand_then_")}, 1.0),
        "futures_after_the_shared_run": shared_futures({k: synthetic[k] for k in synthetic if k.startswith("run_then_")}, 2.0),
    }
    (out_dir / "clips.json").write_text(json.dumps(
        {"fps": FPS, "joint_names": joint_names(model), "clips": meta, "report": report}, indent=1) + "\n")
    (out_dir / "labels.json").write_text(json.dumps(labels, indent=1) + "\n")
    return report


def main(argv: list[str] | None = None) -> None:
    from tasktokens.envs.motion_convert import pybullet_motions_dir

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parents[1] / "data" / "motions_v2")
    parser.add_argument("--motions", type=Path, default=None, help="DeepMimic motions folder (default: pybullet's)")
    args = parser.parse_args(argv)
    report = write_set(args.out, args.motions or pybullet_motions_dir())
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
