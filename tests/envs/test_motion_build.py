"""Motion set v2: the synthetic clips' recipes, their continuity, and the shipped set's metadata."""

import json

import numpy as np
import pytest

from tasktokens.envs import MotionLibrary
from tasktokens.envs.motion import default_motion_dir
from tasktokens.envs.motion_build import RECIPES, build, shared_futures
from tasktokens.envs.motion_synth import Recipe, curve
from tasktokens.envs.text import shipped

V2 = default_motion_dir().with_name("motions_v2")


@pytest.fixture(scope="module")
def real():
    with np.load(default_motion_dir() / "clips.npz") as f:
        return {k: f[k] for k in f.files}


def planar_speed(qpos: np.ndarray, fps: float = 30.0) -> np.ndarray:
    return np.linalg.norm(np.diff(qpos[:, :2], axis=0), axis=1) * fps


def test_a_curve_holds_its_ends_and_joins_knots_with_zero_slope():
    knots = ((1.0, 0.0), (2.0, 1.0))
    assert curve(knots, np.array([0.0, 1.0, 1.5, 2.0, 9.0])) == pytest.approx([0.0, 0.0, 0.5, 1.0, 1.0])
    near = curve(knots, np.array([1.0, 1.001, 1.999, 2.0]))
    assert near[1] - near[0] < 1e-4 and near[3] - near[2] < 1e-4  # smoothstep: flat at the knots
    with pytest.raises(ValueError, match="increasing times"):
        curve(((1.0, 0.0), (1.0, 1.0)), np.zeros(1))


def test_a_warped_clip_moves_its_root_as_much_faster_as_its_rate(real):
    slow, fast = (Recipe(f"walk_x{r}", ("walk",), 4.0, ("a person walks",), rate=((0, r),)) for r in (0.7, 1.4))
    clips = build(real, (slow, fast))
    ratio = planar_speed(clips[fast.name]).mean() / planar_speed(clips[slow.name]).mean()
    assert ratio == pytest.approx(2.0, rel=0.03)
    assert planar_speed(clips[slow.name]).mean() == pytest.approx(0.7 * 0.98, rel=0.05)  # walk: 0.98 m/s


@pytest.mark.parametrize("gait", ["run", "walk"])
def test_a_synthetic_gait_keeps_the_recorded_root_heights(real, gait):
    """Grounding follows the closed cycle's own feet: played at its rate, the synthetic gait's
    pelvis stays in the recorded clip's height range (grounding to the recorded feet once raised
    the run's by 9 cm at every cycle seam, and no expert could track it)."""
    recipe = Recipe(f"{gait}_x1", (gait,), 3.0, ("a person moves",), rate=((0, 1.0),))
    height = build(real, (recipe,))[recipe.name][:, 2]
    recorded = real[gait][:, 2]
    assert recorded.min() - 0.01 <= height.min() and height.max() <= recorded.max() + 0.01


@pytest.mark.parametrize("name", ["walk_then_run", "walk_then_stop", "stand_then_walk", "run_then_walk"])
def test_a_blend_is_continuous_in_pose_and_velocity_at_its_seams(real, name):
    """Across the transition (its knots, +-0.2 s) pose and velocity change no faster than in the
    steady gaits on either side of it."""
    recipe = next(r for r in RECIPES if r.name == name)
    qpos = build(real, (recipe,))[name]
    knots = [t for c in (recipe.rate, recipe.blend, recipe.stand, recipe.curvature) if len(c) > 1 for t, _ in c]
    frames = np.arange(len(qpos) - 2) / 30.0
    seam = (frames >= min(knots) - 0.2) & (frames <= max(knots) + 0.2)
    hinge_step = np.abs(np.diff(qpos[:, 7:], axis=0))[:-1].max(1)
    hinge_acc = np.abs(np.diff(qpos[:, 7:], n=2, axis=0)).max(1) * 30.0 ** 2
    root_acc = np.abs(np.diff(qpos[:, :3], n=2, axis=0)).max(1) * 30.0 ** 2
    for change in (hinge_step, hinge_acc, root_acc):
        assert change[seam].max() <= 1.25 * change[~seam].max()


def planted_foot_slide(qpos: np.ndarray, fps: float = 30.0, contact: float = 0.015) -> np.ndarray:
    """Per frame, the planar speed of the least-sliding foot on the floor (0 with both feet up):
    in a physical gait one foot stands still at every step."""
    import mujoco

    from tasktokens.assets.humanoid import FOOT_BODIES, humanoid_model
    from tasktokens.envs.motion_build import posed

    model = humanoid_model()
    sim = posed(model, qpos)
    heights = np.stack([sim.lowest_box_corner([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f)])
                        for f in FOOT_BODIES], axis=1)
    feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f) - 1 for f in FOOT_BODIES]
    speed = np.linalg.norm(np.diff(sim.bodies().pos.numpy()[:, feet, :2], axis=0), axis=2) * fps
    down = (heights[1:] < contact) & (heights[:-1] < contact)
    return np.where(down.any(1), np.where(down, speed, np.inf).min(1), 0.0)


def test_a_start_from_the_stand_slides_no_foot_more_than_the_gait_itself(real):
    """The stand blends into the gait's mid-stance: over the start (1-2 s) the standing foot
    slides no more than in the steady walk after it (blended into an arbitrary phase over 1 s it
    slid at 0.52 m/s, and no expert tracked the start)."""
    recipe = next(r for r in RECIPES if r.name == "stand_then_walk")
    slide = planted_foot_slide(build(real, (recipe,))[recipe.name])
    windows = slide[: len(slide) // 6 * 6].reshape(-1, 6).mean(1)  # 0.2 s windows
    start, steady = windows[5:10], windows[12:]
    assert start.max() <= steady.max()


def test_distinct_futures_are_counted_with_their_mirrors(real):
    straight = build(real, (Recipe("a", ("walk",), 5.0, ("x",)),))["a"]
    arc = build(real, (Recipe("b", ("walk",), 5.0, ("x",), curvature=((1.0, 0.0), (1.5, 0.5))),))["b"]
    assert shared_futures({"a": straight, "a2": straight.copy()}, 1.0) == 1
    assert shared_futures({"a": straight, "b": arc}, 1.0) == 3  # straight, left and its mirror right


def test_the_shipped_v2_set_labels_every_clip_and_records_each_synthetic_recipe(real):
    meta = json.loads((V2 / "clips.json").read_text())
    labels = json.loads((V2 / "labels.json").read_text())
    synthetic = {name for name, m in meta["clips"].items() if m.get("synthetic")}
    assert synthetic == {r.name for r in RECIPES}
    assert all(meta["clips"][r.name]["recipe"] == r.to_json() for r in RECIPES)
    assert set(labels) == set(meta["clips"]) and all(labels.values())
    texts = {t for ts in labels.values() for t in ts}
    assert texts <= set(shipped())  # every label has a shipped embedding: no text model needed
    assert meta["report"]["futures_after_the_shared_walk"] >= 10
    with np.load(V2 / "clips.npz") as f:  # the stored arrays are what the recipes make
        for name in ("walk_then_arc4", "stand_then_jog"):
            recipe = next(r for r in RECIPES if r.name == name)
            assert np.abs(f[name] - build(real, (recipe,))[name]).max() < 1e-4


def test_the_v2_library_loads_with_mirrors():
    library = MotionLibrary(["stand_then_still", "walk_then_stop"], path=V2)
    assert library.names == ["stand_then_still", "stand_then_still_mirror", "walk_then_stop", "walk_then_stop_mirror"]
    still = library.state(np.array([0]), np.array([2.0]))
    assert still.qvel.abs().max() < 1e-6  # the idle pose does not move


def test_a_straight_clip_goes_straight_and_a_cycle_closes_its_loop(real):
    """The cycle's frame follows its mean travel, not the pelvis's sway, and the recorded loop's
    mismatch is spread over the cycle: no pop once per cycle."""
    clips = build(real, (Recipe("straight", ("walk_forward",), 6.0, ("x",), rate=((0, 1.3),)),
                         Recipe("run", ("run",), 6.0, ("x",))))
    for qpos in clips.values():
        travel = qpos[-1, :2] - qpos[0, :2]
        assert abs(travel[1]) < 0.02 * travel[0]
        step = np.abs(np.diff(qpos[:, 7:], axis=0)).max(1)
        assert step.max() < 2.5 * np.median(step)
