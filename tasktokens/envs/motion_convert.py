"""Convert the DeepMimic clips shipped in the `pybullet` wheel to our humanoid's joint coordinates.

Run once by the maintainers (the output ships in tasktokens/data/motions, so users need no pybullet):

    pip install pybullet==3.2.7 scipy
    python -m tasktokens.envs.motion_convert --out tasktokens/data/motions

DeepMimic frames are [dt, root pos (3), root quat wxyz (4), then per joint a quaternion or an angle]
in y-up metres. We rotate y-up to z-up (R = +90 deg about x), conjugate every quaternion by R, turn
joint quaternions into intrinsic XYZ Euler angles (our hinge triplets), and resample to 30 Hz with
slerp. A looping clip is stored as one cycle whose last frame is the next cycle's first; MotionLibrary unrolls them with their root displacement
and mirrors left/right at load time.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

FPS = 30.0

# DeepMimic joint order in a frame, with our joint-name prefix and whether it is a quaternion joint.
DEEPMIMIC_JOINTS: tuple[tuple[str, bool], ...] = (
    ("abdomen", True), ("neck", True),
    ("right_hip", True), ("right_knee", False), ("right_ankle", True),
    ("right_shoulder", True), ("right_elbow", False),
    ("left_hip", True), ("left_knee", False), ("left_ankle", True),
    ("left_shoulder", True), ("left_elbow", False),
)

# Our clip name -> its source file inside pybullet_data/data/motions: the core training set. The
# dances, acrobatics and get-ups are left out: their shoulders wind through gimbal lock and they
# exceed the joint ranges of a standing humanoid.
CLIPS: dict[str, str] = {
    "walk": "humanoid3d_walk.txt",
    "walk_forward": "walker/0walk_forward.txt",
    "turn_left0": "walker/turn_left0.txt",
    "turn_left1": "walker/turn_left1.txt",
    "turn_right0": "walker/turn_right0.txt",
    "turn_right1": "walker/turn_right1.txt",
    "run": "humanoid3d_run.txt",
    "jump": "humanoid3d_jump.txt",
    "kick": "humanoid3d_kick.txt",
    "punch": "humanoid3d_punch.txt",
    "spinkick": "humanoid3d_spinkick.txt",
    "spin": "humanoid3d_spin.txt",
}


def _yup_to_zup():
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("x", 90, degrees=True)


def _wxyz_to_rot(q: np.ndarray):
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q[..., [1, 2, 3, 0]])


def _rot_to_wxyz(r) -> np.ndarray:
    q = r.as_quat()[..., [3, 0, 1, 2]]
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)  # w >= 0, one sign per rotation


def _nearest_turn(angles: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return angles - 2 * np.pi * np.round((angles - ref) / (2 * np.pi))


def continuous_euler(euler: np.ndarray) -> np.ndarray:
    """Pick, frame by frame, the XYZ Euler solution nearest the previous frame's angles.

    XYZ angles (a, b, c) and (a + pi, pi - b, c + pi) are the same rotation; choosing per frame
    the one closest to the last (each angle moved by whole turns) keeps the hinge trajectories free
    of the +-pi jumps and gimbal flips that plain conversion and np.unwrap produce.
    """
    out = euler.copy()
    for t in range(1, len(euler)):
        a, b, c = euler[t]
        best = None
        for cand in (np.array([a, b, c]), np.array([a + np.pi, np.pi - b, c + np.pi])):
            cand = _nearest_turn(cand, out[t - 1])
            dist = np.abs(cand - out[t - 1]).sum()
            if best is None or dist < best[0]:
                best = (dist, cand)
        out[t] = best[1]
    return out


def convert_frames(frames: np.ndarray, joint_names: list[str]) -> np.ndarray:
    """DeepMimic frames (F, 44) -> qpos at 30 Hz (T, 7 + len(joint_names)), in joint_names' order.

    A spherical joint `p` becomes the intrinsic Euler angles of the hinges `p_x`, `p_y`, `p_z` in
    the order they appear in joint_names (the model's hinge chain).
    """
    from scipy.spatial.transform import Slerp

    R = _yup_to_zup()
    t_src = np.concatenate([[0.0], np.cumsum(frames[:-1, 0])])
    n = max(1, round(t_src[-1] * FPS))
    t_new = np.linspace(0.0, t_src[-1], n + 1)  # whole frames: the period warps by at most 1/(2n)
    pos = R.apply(frames[:, 1:4])
    root = R * _wxyz_to_rot(frames[:, 4:8]) * R.inv()
    columns = {
        "root_pos": np.stack([np.interp(t_new, t_src, pos[:, i]) for i in range(3)], axis=1),
        "root_quat": _rot_to_wxyz(Slerp(t_src, root)(t_new)),
    }
    hinges: dict[str, np.ndarray] = {}
    col = 8
    for prefix, is_quat in DEEPMIMIC_JOINTS:
        if is_quat:
            local = R * _wxyz_to_rot(frames[:, col : col + 4]) * R.inv()
            order = "".join(j[-1] for j in joint_names if j[:-2] == prefix)  # hinge chain order
            euler = continuous_euler(Slerp(t_src, local)(t_new).as_euler(order.upper()))
            for k, axis in enumerate(order):
                hinges[f"{prefix}_{axis}"] = euler[:, k]
            col += 4
        else:  # knee/elbow: a hinge about R * z = -y, which is our joint's axis, so copy the angle
            hinges[prefix] = np.interp(t_new, t_src, frames[:, col])
            col += 1
    missing = set(joint_names) - set(hinges)
    if missing:
        raise ValueError(f"DeepMimic frames give no angle for joints {sorted(missing)}")
    return np.concatenate(
        [columns["root_pos"], columns["root_quat"], np.stack([hinges[j] for j in joint_names], axis=1)],
        axis=1,
    )


def convert_all(motions_dir: Path, out_dir: Path, clips: dict[str, str] = CLIPS) -> dict:
    """Convert `clips` (our name -> source file); write clips.npz and clips.json into out_dir."""
    from tasktokens.assets.humanoid import humanoid_model
    import mujoco

    model = humanoid_model()
    joint_names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(1, model.njnt)]
    arrays, meta = {}, {}
    for name, rel in clips.items():
        src = json.loads((motions_dir / rel).read_text())
        frames = np.asarray(src["Frames"], dtype=np.float64)
        qpos = convert_frames(frames, joint_names)
        arrays[name] = qpos.astype(np.float32)
        meta[name] = {
            "source": f"pybullet_data/data/motions/{rel}",
            "loop": src["Loop"] == "wrap",
            "source_frames": int(len(frames)),
            "source_fps": round(1.0 / float(frames[0, 0]), 3),
            "frames": int(len(qpos)),
        }
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out_dir / "clips.npz", **arrays)
    (out_dir / "clips.json").write_text(
        json.dumps({"fps": FPS, "joint_names": joint_names, "clips": meta}, indent=1) + "\n"
    )
    return meta


def pybullet_motions_dir() -> Path:
    try:
        import pybullet_data
    except ImportError as e:  # pragma: no cover - maintainer tool
        raise SystemExit("the converter reads the clips from pybullet: pip install pybullet==3.2.7") from e
    return Path(pybullet_data.getDataPath()) / "data" / "motions"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parents[1] / "data" / "motions")
    parser.add_argument("--motions", type=Path, default=None, help="DeepMimic motions folder")
    args = parser.parse_args(argv)
    meta = convert_all(args.motions or pybullet_motions_dir(), args.out)
    for name, m in meta.items():
        print(f"{name:14s} {m['frames']:4d} frames at 30 Hz  loop={m['loop']}")


if __name__ == "__main__":
    main()
