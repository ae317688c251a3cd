"""The joint torque one unit of action asks of this humanoid, beside AMP's humanoid (same skeleton).

    python benchmarks/action_torque.py --results benchmarks/RESULTS.md

A policy's exploration noise is set in action units (the paper: sigma exp(-2.9)), and one unit is
kp x scale of PD-target torque, scale by the ASE/MaskedMimic rule on each joint's limits. AMP's
humanoid (IsaacGymEnvs `assets/mjcf/amp_humanoid.xml`: the DeepMimic skeleton, its controllers
trained with the sigma fixed at exp(-2.9)) has other gains and narrower limits; its figures below
are facts read from that file (right side, degrees; joint stiffness, which Isaac Gym's PD drive uses).
The ratio's log is how much stronger the same sigma is here: exp(-2.9) here is AMP's exp(-2.9 + ln ratio).
"""

from __future__ import annotations

import argparse
import math
import time

import mujoco

from tasktokens.assets.humanoid import action_offset_scale, hinge_offset_scale, humanoid_model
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


def torque_table() -> str:
    model = humanoid_model()
    _, scales = action_offset_scale(model)
    lines = ["| joint | ours: kp x scale (N m) | AMP's | ratio | exp(-2.9) here is AMP's |", "|---|---|---|---|---|"]
    for a in range(model.nu):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[a, 0])
        if name not in AMP:
            continue
        ours = float(model.actuator_gainprm[a, 0]) * scales[a]
        range_deg, kp = AMP[name]
        theirs = kp * hinge_offset_scale(name, *(math.radians(x) for x in range_deg))[1]
        ratio = ours / theirs
        lines.append(f"| {name} | {ours:.0f} | {theirs:.0f} | {ratio:.1f} | exp({-2.9 + math.log(ratio):.1f}) |")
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
                      "ours from tasktokens/assets/humanoid.py", time.perf_counter() - start, table)


if __name__ == "__main__":
    main()
