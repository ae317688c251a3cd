"""The joint torque one unit of action asks of this humanoid, beside AMP's humanoid (same skeleton).

    python benchmarks/action_torque.py --results benchmarks/RESULTS.md

A policy's exploration noise is set in action units (the paper: sigma exp(-2.9)), and one unit is
kp x scale of PD-target torque, scale by the ASE/MaskedMimic rule on each joint's limits. AMP's
humanoid (IsaacGymEnvs `assets/mjcf/amp_humanoid.xml`: the DeepMimic skeleton, its controllers
trained with the sigma fixed at exp(-2.9)) has other gains and narrower limits; its figures below
are facts read from that file (right side, degrees; joint stiffness, which Isaac Gym's PD drive uses).
The ratio's log is how much stronger the same sigma is here: exp(-2.9) here is AMP's exp(-2.9 + ln ratio).
One column group per actuation of ours (assets/humanoid.py): "deepmimic", every shipped checkpoint's,
and "amp", AMP's gains on the action scale the motion set needs.
"""

from __future__ import annotations

import argparse
import math
import time

import mujoco

from tasktokens.assets.humanoid import ACTUATIONS, action_offset_scale, hinge_offset_scale, humanoid_model
from tasktokens.bench import write_results

# joint: (range in degrees, stiffness) of AMP's humanoid
AMP = {
    "abdomen_x": ((-60, 60), 600), "abdomen_y": ((-60, 90), 600), "abdomen_z": ((-50, 50), 600),
    "neck_x": ((-50, 50), 50), "neck_y": ((-40, 60), 50), "neck_z": ((-45, 45), 50),
    "right_shoulder_x": ((-180, 45), 200), "right_shoulder_y": ((-180, 60), 200), "right_shoulder_z": ((-90, 90), 200),
    "right_elbow": ((-160, 0), 150),
    "right_hip_x": ((-60, 15), 300), "right_hip_y": ((-140, 60), 300), "right_hip_z": ((-60, 35), 300),
    "right_knee": ((0, 160), 300),
    "right_ankle_x": ((-30, 30), 200), "right_ankle_y": ((-55, 55), 200), "right_ankle_z": ((-40, 40), 200),
}


def torque_per_action(actuation: str) -> dict[str, float]:
    """kp x scale (N m per unit of action) of each of our right-side hinges that AMP's humanoid has."""
    model = humanoid_model(actuation)
    _, scales = action_offset_scale(model, actuation)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in model.actuator_trnid[:, 0]]
    return {n: float(model.actuator_gainprm[a, 0]) * scales[a] for a, n in enumerate(names) if n in AMP}


def amp_torque_per_action(name: str) -> float:
    range_deg, kp = AMP[name]
    return kp * hinge_offset_scale(name, *(math.radians(x) for x in range_deg))[1]


def torque_table() -> str:
    """One row per joint: each of our actuations' torque per unit of action, AMP's, and the ratios."""
    ours = {name: torque_per_action(name) for name in ACTUATIONS}
    header = " | ".join(f"{a}: kp x scale (N m) | ratio | exp(-2.9) is AMP's" for a in ours)
    lines = [f"| joint | AMP's (N m) | {header} |", "|---|---|" + "---|---|---|" * len(ours)]
    for name in AMP:
        theirs = amp_torque_per_action(name)
        cells = []
        for per_joint in ours.values():
            ratio = per_joint[name] / theirs
            cells.append(f"{per_joint[name]:.0f} | {ratio:.1f} | exp({-2.9 + math.log(ratio):.1f})")
        lines.append(f"| {name} | {theirs:.0f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    start = time.perf_counter()
    table = torque_table()
    print(table)
    if args.results:
        write_results(args.results, "action_torque", "Torque per unit of action, ours against AMP's humanoid",
                      f"python benchmarks/action_torque.py --results {args.results}",
                      "right-side joints; AMP's stiffness and limits from IsaacGymEnvs' amp_humanoid.xml (module doc); "
                      "ours from tasktokens/assets/humanoid.py, one column group per actuation", time.perf_counter() - start, table)


if __name__ == "__main__":
    main()
