"""Env throughput: HumanoidEnv vs raw MuJoCo stepping of the same model vs torchrl GymEnv.

Every figure is control steps per second with uniform random actions in [-1, 1]. In one run, for
each batch size N, the three are measured in alternation for a few rounds and the median of each is
reported, so that the ratios compare measurements taken under the same machine load:

* raw MuJoCo: `mujoco.batch.Batch` (and, for the record, `mujoco.rollout`) on the same model with
  the same threads and 4 substeps per control step, with no Python beyond filling the controls:
  the physical limit of this machine;
* HumanoidEnv, bare and as `make_env("upright", N)` returns it (+ StepCounter, RewardSum), stepped
  as a torchrl collector steps it (`step_and_maybe_reset`: actions, physics, observation, reward,
  done, partial resets of the envs that fell);
* GymEnv: torchrl `GymEnv("Humanoid-v5")` in a `SerialEnv(N)`, the standard torchrl way.
"""

from __future__ import annotations

import os
import statistics
import time
from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np
import torch

from tasktokens.assets.humanoid import FRAME_SKIP, action_offset_scale, humanoid_model


@dataclass
class Row:
    num_envs: int
    raw_batch: float
    raw_rollout: float
    env: float  # the bare HumanoidEnv
    made_env: float  # make_env: HumanoidEnv + StepCounter + RewardSum
    gym: float | None

    @property
    def env_vs_raw(self) -> float:
        return self.env / max(self.raw_batch, self.raw_rollout)

    @property
    def made_env_vs_raw(self) -> float:
        return self.made_env / max(self.raw_batch, self.raw_rollout)

    @property
    def env_vs_gym(self) -> float | None:
        return None if self.gym is None else self.env / self.gym


def _timed(step, min_seconds: float) -> float:
    """Steps of `step()` per second over at least min_seconds (after one warm-up call)."""
    step()
    count, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < min_seconds:
        count += step()
    return count / elapsed


def raw_batch_rate(num_envs: int, nthread: int, seconds: float) -> float:
    model = humanoid_model()
    offset, scale = (np.asarray(v) for v in action_offset_scale(model))
    batch = mujoco.batch.Batch(model, nsim=num_envs, nthread=nthread, persistent=True)
    ctrl = batch.bind("ctrl")
    rng = np.random.default_rng(0)
    stage = mujoco.mjtStage.mjSTAGE_VEL.value

    def step() -> int:
        ctrl[:] = offset + scale * rng.uniform(-1, 1, ctrl.shape)
        batch.step(nstep=FRAME_SKIP, stage=stage)
        return num_envs

    return _timed(step, seconds)


def raw_rollout_rate(num_envs: int, nthread: int, seconds: float) -> float:
    from mujoco import rollout

    model = humanoid_model()
    offset, scale = (np.asarray(v) for v in action_offset_scale(model))
    data = [mujoco.MjData(model) for _ in range(nthread)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data[0], state0, spec)
    state = np.tile(state0, (num_envs, 1))
    rng = np.random.default_rng(0)
    runner = rollout.Rollout(nthread=nthread)

    def step() -> int:
        nonlocal state
        control = offset + scale * rng.uniform(-1, 1, (num_envs, 1, model.nu))
        states, _ = runner.rollout(model, data, state, control, nstep=FRAME_SKIP)
        state = states[:, -1]
        return num_envs

    try:
        return _timed(step, seconds)
    finally:
        runner.close()


def _torchrl_rate(env, seconds: float) -> float:
    td = env.reset()
    n = env.batch_size.numel()

    def step() -> int:
        nonlocal td
        td.set("action", torch.rand(env.action_spec.shape) * 2 - 1)
        _, td = env.step_and_maybe_reset(td)
        return n

    return _timed(step, seconds)


def env_rate(num_envs: int, nthread: int, seconds: float, motion=None, task: str = "upright") -> float:
    from tasktokens.envs import HumanoidEnv
    from tasktokens.envs.tasks import TASKS

    env = HumanoidEnv(TASKS[task](), num_envs=num_envs, reset_mode="motion", motion=motion, seed=0, nthread=nthread)
    return _torchrl_rate(env, seconds)


def made_env_rate(num_envs: int, nthread: int, seconds: float, motion=None) -> float:
    from tasktokens.envs import make_env

    return _torchrl_rate(make_env("upright", num_envs, seed=0, nthread=nthread, motion=motion), seconds)


def gym_rate(num_envs: int, seconds: float) -> float:
    from torchrl.envs import GymEnv, SerialEnv

    env = SerialEnv(num_envs, lambda: GymEnv("Humanoid-v5"))
    try:
        return _torchrl_rate(env, seconds)
    finally:
        env.close()


def run(sizes: tuple[int, ...] = (16, 64, 256), rounds: int = 3, seconds: float = 1.5,
        gym: bool = True, nthread: int | None = None) -> list[Row]:
    from tasktokens.envs import MotionLibrary

    nthread = nthread or os.cpu_count() or 1
    motion = MotionLibrary()
    rows = []
    for n in sizes:
        samples: dict[str, list[float]] = {k: [] for k in ("raw_batch", "raw_rollout", "env", "made_env", "gym")}
        for _ in range(rounds):
            samples["raw_batch"].append(raw_batch_rate(n, nthread, seconds))
            samples["env"].append(env_rate(n, nthread, seconds, motion))
            samples["raw_rollout"].append(raw_rollout_rate(n, nthread, seconds))
            samples["made_env"].append(made_env_rate(n, nthread, seconds, motion))
            if gym:
                samples["gym"].append(gym_rate(n, seconds))
        med = {k: statistics.median(v) if v else None for k, v in samples.items()}
        rows.append(Row(n, med["raw_batch"], med["raw_rollout"], med["env"], med["made_env"], med["gym"]))
    return rows


def task_rates(tasks: tuple[str, ...], num_envs: int, rounds: int, seconds: float,
               nthread: int | None = None) -> dict[str, float]:
    """Bare HumanoidEnv steps/s per task (and for "upright", the plain env), alternating rounds."""
    from tasktokens.envs import MotionLibrary

    nthread = nthread or os.cpu_count() or 1
    motion = MotionLibrary()
    names = ("upright", *[t for t in tasks if t != "upright"])
    samples: dict[str, list[float]] = {t: [] for t in names}
    for _ in range(rounds):
        for t in names:
            samples[t].append(env_rate(num_envs, nthread, seconds, motion, task=t))
    return {t: statistics.median(v) for t, v in samples.items()}


def format_task_table(rates: dict[str, float], num_envs: int) -> str:
    plain = rates["upright"]
    lines = [f"| task (N={num_envs}) | steps/s | / plain env (upright) |", "|---|---|---|"]
    lines += [f"| {t} | {r:,.0f} | {100 * r / plain:.0f}% |" for t, r in rates.items()]
    return "\n".join(lines)


def format_table(rows: list[Row]) -> str:
    lines = [
        "| N | raw mujoco.batch | raw mujoco.rollout | HumanoidEnv | / raw | make_env | / raw "
        "| GymEnv Humanoid-v5, SerialEnv(N) | HumanoidEnv / GymEnv |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        gym = "-" if r.gym is None else f"{r.gym:,.0f}"
        ratio = "-" if r.env_vs_gym is None else f"{r.env_vs_gym:.1f}x"
        lines.append(
            f"| {r.num_envs} | {r.raw_batch:,.0f} | {r.raw_rollout:,.0f} | {r.env:,.0f} | "
            f"{100 * r.env_vs_raw:.0f}% | {r.made_env:,.0f} | {100 * r.made_env_vs_raw:.0f}% | {gym} | {ratio} |"
        )
    return "\n".join(lines)


SHIPPED = "shipped"  # the name by which the BFM benchmarks' --bfm asks for the shipped BFM


def add_bfm_flag(parser) -> None:
    """`--bfm`, repeatable: the BFMs a benchmark measures side by side in one run."""
    parser.add_argument("--bfm", action="append", default=None,
                        help=f"BFM checkpoint, repeatable ('{SHIPPED}' or none given: the shipped one)")


def bfm_names(args) -> list[str]:
    """The --bfm names given, or the shipped BFM's alone."""
    return args.bfm or [SHIPPED]


def bfm_path(name: str) -> str | None:
    """The checkpoint path of a --bfm name (None: the shipped BFM, as load_bfm reads it)."""
    return None if name == SHIPPED else name


def bfm_label(name: str, bfm) -> str:
    """A --bfm name with the first 8 digits of its BFM's content hash, as the tables and provenance cite it."""
    from tasktokens.modules.bfm import content_hash

    return f"{name} ({content_hash(bfm)[:8]})"


def machine() -> str:
    return f"{os.cpu_count()} cores, torch {torch.__version__}, mujoco {mujoco.__version__}, {torch.get_num_threads()} torch threads"


def section(title: str, command: str, details: str, seconds: float, table: str) -> str:
    """A RESULTS.md section: what was measured, the command, the machine and run length, the table."""
    return (f"## {title}\n\nCommand: `{command}`\n\nMachine: {machine()}; {details}; "
            f"the run took {seconds:.0f} s.\n\n{table}")


def write_results(path: str, name: str, title: str, command: str, details: str, seconds: float, table: str) -> None:
    """Write (or replace) the RESULTS.md section `name` with a benchmark's table and provenance."""
    write_section(path, name, section(title, command, details, seconds, table))


def write_section(path: str, name: str, body: str) -> None:
    """Replace (or append) the section between `<!-- name:begin -->` and `<!-- name:end -->`."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    text = open(path).read() if os.path.exists(path) else "# Benchmark results\n"
    block = f"{begin}\n{body.strip()}\n{end}"
    if begin in text and end in text:
        text = text[: text.index(begin)] + block + text[text.index(end) + len(end):]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    with open(path, "w") as f:
        f.write(text)


def write_env_results(path: str, sizes: tuple[int, ...], rounds: int, seconds: float, no_gym: bool,
                      elapsed: float, table: str) -> None:
    """The env-throughput section of RESULTS.md, with the command that measures it and what it compares."""
    command = (f"tasktokens bench --sizes {','.join(map(str, sizes))} --rounds {rounds} --seconds {seconds} "
               f"--results {path}{' --no-gym' if no_gym else ''}")
    details = (
        f"medians of {rounds} alternating rounds of {seconds} s each. Raw = `mujoco.batch` / `mujoco.rollout` "
        "stepping the same model with the same threads and 4 substeps, no Python beyond the controls "
        "(HumanoidEnv / raw divides by the faster of the two). HumanoidEnv (bare, and as make_env returns it "
        "with StepCounter and RewardSum) is stepped as a torchrl collector steps it (`step_and_maybe_reset`, "
        "with partial resets of the envs that fell, which under random actions happens at nearly every step)"
    )
    write_results(path, "env_throughput", "Env throughput (control steps/s, random actions)", command, details,
                  elapsed, table)


def write_task_results(path: str, tasks: tuple[str, ...], num_envs: int, rounds: int, seconds: float,
                       elapsed: float, table: str) -> None:
    """The task-overhead section of RESULTS.md."""
    command = (f"tasktokens bench --tasks {','.join(tasks)} --sizes {num_envs} --rounds {rounds} --seconds {seconds} "
               f"--results {path}")
    details = (f"medians of {rounds} alternating rounds; each task's goal, reward, success and observation work "
               "against the plain env (the upright task)")
    write_results(path, "task_overhead", "Task overhead (bare HumanoidEnv steps/s with each task, random actions)",
                  command, details, elapsed, table)

