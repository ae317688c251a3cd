"""The `tasktokens` command: a thin layer over the Python API."""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import time
from pathlib import Path

from tasktokens.names import ACTUATION_NAMES, DEFAULT_ACTUATION, EVAL_METHODS, METHODS, TRAINABLE_TASKS
from tasktokens.stopping import interrupt_behind, stop_on_sigterm


def _sizes(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(s) for s in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated env counts, got {text!r}") from None
    if any(s < 1 for s in sizes):
        raise argparse.ArgumentTypeError(f"env counts must be >= 1, got {text!r}")
    return sizes


def _tasks(text: str) -> tuple[str, ...]:
    from tasktokens.envs.tasks import TASKS

    names = tuple(t for t in text.split(",") if t)
    unknown = [t for t in names if t not in TASKS]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown tasks {unknown}; known: {sorted(TASKS)}")
    return names


def _bench_tasks(args: argparse.Namespace) -> None:
    from tasktokens import bench

    start = time.perf_counter()
    n = args.sizes[0]
    table = bench.format_task_table(bench.task_rates(args.tasks, n, args.rounds, args.seconds), n)
    print(table)
    if args.results:
        bench.write_task_results(args.results, args.tasks, n, args.rounds, args.seconds, time.perf_counter() - start,
                                 table)
        print(f"wrote {args.results}")


def _bench(args: argparse.Namespace) -> None:
    from tasktokens import bench

    if args.rounds < 1 or args.seconds <= 0:
        raise ValueError("--rounds must be >= 1 and --seconds > 0")
    if not args.no_gym and not args.tasks:
        _require("gymnasium", "bench", "--no-gym leaves out the torchrl GymEnv baseline")
    if args.tasks:
        return _bench_tasks(args)
    start = time.perf_counter()
    rows = bench.run(args.sizes, rounds=args.rounds, seconds=args.seconds, gym=not args.no_gym)
    table = bench.format_table(rows)
    print(table)
    if args.results:
        bench.write_env_results(args.results, args.sizes, args.rounds, args.seconds, args.no_gym,
                                time.perf_counter() - start, table)
        print(f"wrote {args.results}")


def _resume(args: argparse.Namespace, run_dir: str, checkpoint: str = "checkpoint.pt") -> bool:
    """Whether a run continues from its checkpoint in run_dir: by default when there is one;
    --resume insists on one, --restart ignores it."""
    if args.resume and args.restart:
        raise ValueError("--resume and --restart contradict each other: pick one")
    if args.resume and not (Path(run_dir) / checkpoint).exists():
        raise FileNotFoundError(f"--resume: {run_dir} has no {checkpoint} to continue from")
    return not args.restart


def _warm_start_wanted(args: argparse.Namespace, resume: bool, checkpoint: str) -> bool:
    """Whether --init applies: to a new run only; a run that continues from its own state in
    --run-dir ignores it."""
    return bool(args.init) and not (resume and (Path(args.run_dir) / checkpoint).exists())


def _add_resume_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --run-dir, and fail if it has no checkpoint (without a flag, "
                        "a run continues when there is one)")
    p.add_argument("--restart", action="store_true", help="ignore an existing checkpoint")


def _pretrain_expert(args: argparse.Namespace) -> None:
    import torch

    from tasktokens.checkpoints import check_actuation, load_checkpoint
    from tasktokens.envs import MotionLibrary, make_env
    from tasktokens.modules.expert import hold_log_std, make_tracking_critic, make_tracking_expert
    from tasktokens.training.distributed import init_from_env
    from tasktokens.training.ppo import PPOConfig, read_training_checkpoint, train_ppo

    stop_on_sigterm()
    init_from_env()  # under torchrun: one rank of a data-parallel run
    _set_threads(args.threads)
    env = make_env("tracking", args.envs, seed=args.seed, motion=MotionLibrary(args.clips, path=args.motion),
                   actuation=args.actuation)
    env.base_env.task.resync = args.resync
    hidden = tuple(args.hidden)
    torch.manual_seed(args.seed)  # the networks' initialisation follows --seed, not the process
    actor = make_tracking_expert(env, hidden, fixed_log_std=args.fixed_log_std)
    critic = make_tracking_critic(env, hidden)
    resume = _resume(args, args.run_dir)
    own = Path(args.run_dir) / "checkpoint.pt"
    if resume and own.exists():
        recorded = (read_training_checkpoint(own).get("metadata") or {}).get("expert_fixed_log_std")
        if recorded != args.fixed_log_std:
            raise ValueError(f"{own} was trained with --fixed-log-std {recorded}; resume it with the same "
                             f"(got {args.fixed_log_std}), or --restart")
    if _warm_start_wanted(args, resume, "checkpoint.pt"):
        record = load_checkpoint(args.init)
        check_actuation(record, env, args.init)
        actor.load_state_dict(record["actor"])  # a warm start: weights and normalisers, not the optimiser
        fresh_critic = "critic" not in record  # a policy export (export-policy) has none
        if not fresh_critic:
            critic.load_state_dict(record["critic"])
        if args.fixed_log_std is not None:
            hold_log_std(actor, args.fixed_log_std)  # not the learned one it loaded
        print(f"warm start from {args.init} ({record.get('frames', 0):,} frames there"
              f"{'; a policy export: the critic starts fresh' if fresh_critic else ''})")
    config = PPOConfig.expert(total_frames=args.frames, frames_per_batch=args.envs * args.horizon, epochs=args.epochs,
                              minibatch=args.minibatch, lr=args.lr, seed=args.seed,
                              checkpoint_minutes=args.checkpoint_minutes)
    result = train_ppo(env, actor, critic, config, args.run_dir, resume=resume,  # the checkpoint says its architecture
                       metadata={"expert_hidden": list(hidden), "expert_fixed_log_std": args.fixed_log_std,
                                 "expert_resync": args.resync})
    print({k: round(v, 4) if isinstance(v, float) else v for k, v in result.items()})


def _specialist(entry: str) -> tuple[list[str], str]:
    """--specialist CLIP[,CLIP...]=CHECKPOINT as (clips, checkpoint)."""
    clips, sep, path = entry.partition("=")
    if not sep or not clips or not path:
        raise ValueError(f"--specialist takes CLIP[,CLIP...]=CHECKPOINT, got {entry!r}")
    return [c for c in clips.split(",") if c], path


def _pretrain_distill(args: argparse.Namespace) -> None:
    import torch

    from tasktokens.checkpoints import load_checkpoint, recorded_actuation
    from tasktokens.envs import MotionLibrary, make_env
    from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel
    from tasktokens.modules.expert import make_labeller
    from tasktokens.training.distill import DistillConfig, distill
    from tasktokens.training.distributed import init_from_env

    stop_on_sigterm()
    init_from_env()  # under torchrun: one rank of a data-parallel run
    _set_threads(args.threads)
    record = load_checkpoint(args.expert)
    actuation = recorded_actuation(record)  # the student acts on its expert's humanoid
    env = make_env("tracking", args.envs, seed=args.seed, priors="jc+text",
                   motion=MotionLibrary(args.clips, path=args.motion), actuation=actuation)
    expert = make_labeller(env, record, [_specialist(entry) for entry in args.specialist], args.expert_hidden)
    torch.manual_seed(args.seed)  # the student's initialisation follows --seed, not the process
    student = BehaviorFoundationModel(BFMConfig.paper() if args.paper else BFMConfig())
    resume = _resume(args, args.run_dir, "distill_state.pt")
    if _warm_start_wanted(args, resume, "distill_state.pt"):
        _warm_start_student(student, args.init, actuation)
    config = DistillConfig(total_frames=args.frames, steps_per_iteration=args.horizon, epochs=args.epochs,
                           minibatch=args.minibatch, seed=args.seed, checkpoint_minutes=args.checkpoint_minutes,
                           expert_warmup_frames=args.expert_warmup_frames, lr_decay_frames=args.lr_decay_frames,
                           rollout_log_std=args.rollout_log_std, noise_ramp_start=args.noise_ramp_start,
                           noise_ramp_frames=args.noise_ramp_frames, rollout_latent=args.rollout_latent,
                           kl_free_nats=args.kl_free_nats, jc_pattern=args.jc_pattern, walk_prompts=args.walk_prompts,
                           ask_prompts=args.ask_prompts, ask_speed_cap=args.ask_speed_cap,
                           prior_weight=args.prior_action_weight, leash=args.leash, resync=args.resync,
                           **({} if args.drift is None else {"drift": args.drift}))
    result = distill(env, expert, student, config, args.run_dir, resume=resume)
    print({k: round(v, 4) if isinstance(v, float) else v for k, v in result.items()})


def _warm_start_student(student, path: str, actuation: str) -> None:
    """Start a distillation from another run's student (weights and normalisers, not the optimiser
    or the schedules): how a run goes on when stage 1 has learnt more clips, since a resumed run
    keeps its clip set."""
    from tasktokens.modules.bfm import load_bfm

    warm = load_bfm(path, frozen=False)
    if warm.config != student.config:
        raise ValueError(f"--init {path} is a BFM of another size ({warm.config}) than this run's ({student.config})")
    if warm.actuation != actuation:
        raise ValueError(f"--init {path} was distilled on the {warm.actuation!r} actuation, this run's expert on "
                         f"{actuation!r}")
    student.load_state_dict(warm.state_dict())
    print(f"warm start from {path} ({warm.metrics.get('frames', 0):,} frames there)")


def _trained_bfm(checkpoint: str, bfm_path: str | None):
    """The BFM inside a `tasktokens train` checkpoint's policy, and a line saying which one it is:
    fine-tuned (finetune) or the frozen one it was trained against (task_tokens)."""
    from tasktokens.modules.bfm import BehaviorFoundationModel
    from tasktokens.training.task_tokens import load_policy

    actor, meta = load_policy(checkpoint, bfm_path)
    bfm = next((m for m in actor.modules() if isinstance(m, BehaviorFoundationModel)), None)
    if bfm is None:
        raise ValueError(f"{checkpoint} is a {meta['method']} checkpoint: its policy has no BFM to track with; "
                         "evaluate it with `tasktokens eval`")
    state = "fine-tuned" if meta["method"] == "finetune" else "frozen, unchanged by training"
    return bfm, f"the BFM of a {meta['task']}/{meta['method']} run at {meta['frames']:,} frames ({state})"


def _eval_tracking(args: argparse.Namespace) -> None:
    import json

    from tasktokens.checkpoints import checkpoint_kind, load_checkpoint, recorded_actuation
    from tasktokens.envs import MotionLibrary, make_env
    from tasktokens.modules.bfm import content_hash
    from tasktokens.training import evaluate as ev

    steps = ev.MAX_STEPS if args.steps is None else args.steps
    record = load_checkpoint(args.checkpoint)
    motion = MotionLibrary(path=args.motion)
    kind = checkpoint_kind(record)
    if args.bfm is not None and kind != "task":
        raise ValueError("--bfm is for a task checkpoint (of `tasktokens train`)")
    if args.latent != "prior" and kind == "expert":
        raise ValueError("--latent is for a BFM; a stage-1 expert has no latent")
    if kind == "expert":
        from tasktokens.modules.expert import load_tracking_expert  # a stage-1 expert checkpoint

        actuation = recorded_actuation(record)
        env = make_env("tracking", 1, motion=motion, actuation=actuation)
        expert = load_tracking_expert(record, env, args.expert_hidden)  # read once, above
        runs = {"expert": ev.evaluate_tracking(ev.expert_policy(expert), motion, steps, actuation=actuation)}
        zero_shot, bfm_hash = None, None
    else:
        if kind == "task":
            bfm, which = _trained_bfm(args.checkpoint, args.bfm)
            print(f"evaluating {which}")
        else:
            from tasktokens.modules.bfm import load_bfm

            bfm = load_bfm(args.checkpoint)
        runs = {c: ev.evaluate_tracking(ev.bfm_policy(bfm, c, args.latent), motion, steps, actuation=bfm.actuation)
                for c in ev.CONDITIONING}
        zero_shot, bfm_hash = ev.zero_shot_walk(bfm, steps), content_hash(bfm)
    report = {"checkpoint": str(args.checkpoint), "bfm_hash": bfm_hash, "latent": args.latent, "per_clip": runs,
              "summary": {name: ev.summary(rows) for name, rows in runs.items()},
              "zero_shot_walk_forward_speed": zero_shot}
    for name, rows in runs.items():
        print(f"== {name}: {report['summary'][name]}")
        for r in rows:
            print(f"  {r['clip']:20s} success={r['success']!s:5s} error={r['mean_error_cm']:6.1f} cm "
                  f"steps={r['steps']}/{r['clip_steps']}")
    if zero_shot is not None:
        print(f"zero-shot 'a person walks forward': {zero_shot:.2f} m/s forward")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=1)
        print(f"wrote {args.out}")


def _non_negative_float(text: str) -> float:
    """argparse type of a finite number >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return value


def _probability(text: str) -> float:
    """argparse type of a probability in [0, 1]."""
    value = _non_negative_float(text)
    if value > 1:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1], got {text!r}")
    return value


def _positive_float(text: str) -> float:
    """argparse type of a finite number > 0."""
    value = _non_negative_float(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def _finite_log_std(text: str) -> float:
    """argparse type of a log-std flag: a finite number."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite log-std, got {text!r}")
    return value


def _count(minimum: int):
    """argparse type of a count flag: an integer >= minimum (1 for sizes; 0 where 0 has a meaning
    that the flag's help states)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


POSITIVE, NON_NEGATIVE = _count(1), _count(0)
def _device(text: str) -> str:
    """A --device that torch knows and this machine has."""
    import torch

    try:
        device = torch.device(text)
    except RuntimeError:
        raise argparse.ArgumentTypeError(f"not a torch device: {text!r} (cpu, cuda, cuda:1, ...)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise argparse.ArgumentTypeError(f"{text!r}: this machine has no CUDA device (torch {torch.__version__})")
    return text


THREADS_HELP = ("torch threads, and so the env's MuJoCo threads (0: the cores not busy at start, the core count "
                "less the 1-minute load average; on a busy machine more threads than idle cores is slower)")


def _set_threads(threads: int) -> None:
    from tasktokens.training import set_threads

    set_threads(threads)


def _log_std(text: str) -> float | None:
    """argparse type of --bfm-log-std: a finite number, or "bfm" (None: the BFM's own sigma)."""
    if text == "bfm":
        return None
    try:
        return _finite_log_std(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected a finite log-std or 'bfm', got {text!r}") from None


def _train(args: argparse.Namespace) -> None:
    from dataclasses import replace

    from tasktokens.training.distributed import init_from_env, is_leader
    from tasktokens.training.task_tokens import TaskTokensConfig, train_task

    stop_on_sigterm()
    init_from_env()  # under torchrun: one rank of a data-parallel run
    _set_threads(args.threads)
    config = TaskTokensConfig.paper() if args.paper else TaskTokensConfig()
    if args.envs is not None:
        batch = args.envs * 32
        config = replace(config, num_envs=args.envs, ppo=replace(config.ppo, frames_per_batch=batch,
                                                                 minibatch=min(config.ppo.minibatch, batch)))
    if args.frames is not None:
        config = replace(config, ppo=replace(config.ppo, total_frames=args.frames))
    if args.eval_envs is not None:
        config = replace(config, eval_envs=args.eval_envs)
    if args.eval_every is not None:
        config = replace(config, ppo=replace(config.ppo, eval_every_frames=args.eval_every))
    if args.lr is not None:
        config = replace(config, ppo=replace(config.ppo, lr=args.lr))
    if args.critic_lr is not None:
        config = replace(config, ppo=replace(config.ppo, critic_lr=args.critic_lr))
    if hasattr(args, "bfm_log_std"):  # given on the command line
        config = replace(config, bfm_log_std=args.bfm_log_std)
    config = replace(config, priors=args.priors)
    run_dir = args.run_dir or f"runs/{args.task}_{args.method}"
    result = train_task(args.task, args.method, run_dir, config, bfm_path=args.bfm, seed=args.seed,
                        resume=_resume(args, run_dir), wandb=args.wandb, collector_workers=args.collector_workers,
                        device=args.device)
    if not is_leader():
        return  # rank 0 reports for the run
    if result.get("already_complete"):
        print(f"{run_dir} is already complete at {result['frames']:,} frames (--restart trains it again, "
              "a larger --frames continues it)")
    if "eval_success_rate" in result:
        print(f"{args.task} / {args.method} after {result['frames']:,} frames: eval success "
              f"{result['eval_success_rate']:.1%} over {result['eval_windows']:.0f} windows (300-step episodes)")
    print(f"curves: {run_dir}/curves.png; checkpoint: {run_dir}/checkpoint.pt")


def _policy(args: argparse.Namespace):
    """The one policy `render` takes: a CHECKPOINT or --jc TASK."""
    if args.checkpoint and args.jc:
        raise ValueError("give a CHECKPOINT or --jc TASK, not both")
    if not (args.checkpoint or args.jc):
        raise ValueError("give a CHECKPOINT (of tasktokens train) or --jc TASK")
    from tasktokens.training.task_tokens import load_eval_policy

    return load_eval_policy(args.checkpoint, args.jc, args.bfm)


def _eval(args: argparse.Namespace) -> None:
    import json


    from tasktokens.training.naturalness import NaturalnessReference
    from tasktokens.training.task_eval import evaluate_task, seeds_summary
    from tasktokens.training.task_tokens import load_eval_policy

    if args.checkpoint and args.jc:
        raise ValueError("give CHECKPOINTs or --jc TASK, not both")
    if not (args.checkpoint or args.jc):
        raise ValueError("give a CHECKPOINT (of tasktokens train) or --jc TASK")
    reference = NaturalnessReference()
    runs, kind = [], None
    for checkpoint in args.checkpoint or [None]:
        policy = load_eval_policy(checkpoint, args.jc, args.bfm)
        task, method = policy.task, policy.method
        if kind not in (None, (task, method)):
            raise ValueError(f"evaluate one method's runs (seeds) together: {checkpoint} is {task}/{method}, "
                             f"the first was {kind[0]}/{kind[1]}")
        kind = (task, method)
        result = evaluate_task(policy.actor, policy.eval_env(args.envs, args.seed), naturalness=reference)
        averaged = (f" ({result['success_rate_1s']:.1%} under the 1 s averaged speed rule)"
                    if "success_rate_1s" in result else "")
        print(f"{task} / {method}{f' ({checkpoint})' if len(args.checkpoint) > 1 else ''}: success "
              f"{result['success_rate']:.1%}{averaged} over {int(result['windows'])} windows, return "
              f"{result['episode_return']:.1f}, task error {result['task_error']:.3f}, "
              f"fell in {result['fall_rate']:.1%} of the episodes, naturalness {result['naturalness']:.3f} "
              "(distance to the clips' motion; 0: theirs)")
        runs.append({"checkpoint": checkpoint, **result})
    report = {"task": kind[0], "policy": kind[1], **seeds_summary(runs)}
    if len(runs) > 1:
        print(f"{kind[0]} / {kind[1]}, {len(runs)} runs: success {report['success_rate']:.1%} "
              f"+- {report['success_rate_std']:.1%} (std)")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=1)
        print(f"wrote {args.out}")


def _factors(text: str) -> tuple[float, ...]:
    """argparse type of a sweep axis: comma-separated positive, finite scale factors (checked when
    the command line is read, before any evaluation)."""
    try:
        values = tuple(float(v) for v in text.split(",") if v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    bad = [v for v in values if not (math.isfinite(v) and v > 0)]
    if not values or bad:
        raise argparse.ArgumentTypeError(f"scale factors must be positive and finite, got {text!r}")
    return values


def _writable(path: str | None) -> None:
    """Refuse, before any work, an output path whose folder cannot be written."""
    if path is None:
        return
    folder = Path(path).parent if Path(path).suffix else Path(path)
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir() or not os.access(folder, os.W_OK):
        raise PermissionError(f"cannot write {path}: {folder} is not a writable directory")


def _sweep(args: argparse.Namespace) -> None:
    from tasktokens.training.sweep import sweep, write_sweep
    from tasktokens.training.task_tokens import load_eval_policy

    sources = [(c, None) for c in args.checkpoint] + ([(None, args.jc)] if args.jc else [])
    if not sources:
        raise ValueError("give one or more CHECKPOINTs (of tasktokens train) and/or --jc TASK")
    results, tasks = {}, set()
    for checkpoint, jc in sources:
        policy = load_eval_policy(checkpoint, jc, args.bfm)
        task, method = policy.task, policy.method
        tasks.add(task)
        if len(tasks) > 1:
            raise ValueError(f"a sweep compares policies of one task, got {sorted(tasks)}")
        label = f"{task}/{method}" if f"{task}/{method}" not in results else f"{task}/{method} ({checkpoint})"
        results[label] = rows = sweep(policy.actor, lambda transforms: policy.eval_env(
            args.envs, args.seed, transforms=transforms), args.friction, args.gravity)
        for row in rows:
            print(f"{label}: friction x{row['friction']:<5} gravity x{row['gravity']:<5} "
                  f"success {row['success_rate']:.1%}")
    for path in write_sweep(results, args.out):
        print(f"wrote {path}")


def _require(module: str, extra: str, alternative: str = "") -> None:
    """Refuse, before any work, a command whose optional dependency is not installed."""
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise ImportError(f"this needs the [{extra}] extra ({module} is not installed): "
                          f'pip install -e ".[{extra}]"' + (f"; or {alternative}" if alternative else ""))


def _render(args: argparse.Namespace) -> None:
    _require("imageio_ffmpeg", "video")
    os.environ.setdefault("MUJOCO_GL", "egl")
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from tasktokens.envs import make_env
    from tasktokens.envs.render import render_rollout, write_video

    actor, task, method, priors, actuation = _policy(args)
    # The video goes on past a terminal success (Strike's box down), to show what follows.
    env = make_env(task, 1, seed=args.seed, eval=True, priors=priors, success_termination=False,
                   actuation=actuation).base_env

    def act(td):
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return actor(td.clone()).get("action")

    frames = render_rollout(env, args.steps, act)
    write_video(frames, args.out, fps=round(1 / env.control_dt))
    print(f"{task} / {method}: {len(frames)} frames -> {args.out}")


def _plot(args: argparse.Namespace) -> None:
    import json
    from pathlib import Path

    from tasktokens.training.plots import plot_runs

    def labelled(item: str) -> tuple[str, str]:
        label, _, path = item.rpartition("=")
        return label or Path(path).name, path

    runs = {label: path.split(",") for label, path in map(labelled, args.runs)}  # a label's seeds: DIR,DIR
    baselines = {label: json.loads(Path(path).read_text())["success_rate"]
                 for label, path in map(labelled, args.baseline)}
    print(f"wrote {plot_runs(runs, args.out, args.title, baselines)}")


def _list_tasks(args: argparse.Namespace) -> None:
    from tasktokens.envs.tasks import TASKS

    for name in TRAINABLE_TASKS:
        task = TASKS[name]
        print(f"{name}\n  goal:    {task.goal_text}\n  success: {task.success_text}")


def _list_prompts(args: argparse.Namespace) -> None:
    from tasktokens.envs.text import shipped

    prompts = sorted(shipped())
    print(f"{len(prompts)} prompts ship with their embeddings (any other needs pip install -e \".[text]\"):")
    for prompt in prompts:
        print(f"  {prompt}")


def _table(args: argparse.Namespace) -> None:
    from tasktokens.training import table as tb
    from tasktokens.training.task_tokens import TaskTokensConfig

    stop_on_sigterm()
    _set_threads(args.threads)
    root, out = Path(args.root), Path(args.out)
    cells = tb.cells(args.tasks, args.methods, args.seeds, args.other_seeds)
    if not args.aggregate_only:
        if args.nice:
            os.nice(args.nice)
        for i, cell in enumerate(cells, 1):
            print(f"[{i}/{len(cells)}] {cell.task} / {cell.method} / seed {cell.seed}", flush=True)
            result = tb.run_cell(cell, root, args.frames, TaskTokensConfig(), args.bfm, args.eval_envs)
            state = (f"success {result['success_rate']:.1%} over {result['windows']:.0f} windows"
                     if "success_rate" in result else f"{result.get('status')}: {result.get('error')}")
            print(f"    {state}", flush=True)
    shown = tb.table_cells(root, args.tasks)
    table = tb.aggregate(root, shown, args.frames)
    command = tb.table_command(shown, args.frames, args.eval_envs, args.root, args.out, args.bfm)
    tb.write_table(table, out, command, args.bfm or "the shipped one")
    print(f"wrote {out}")


def _csv(choices: tuple[str, ...]):
    """argparse type of a comma-separated subset of `choices`."""
    def parse(text: str) -> list[str]:
        names = [t for t in text.split(",") if t]
        unknown = [t for t in names if t not in choices]
        if not names or unknown:
            raise argparse.ArgumentTypeError(f"expected names among {', '.join(choices)}, got {text!r}")
        return names

    return parse


def _one_line(error: BaseException) -> str:
    """An expected failure as one line: OSError's own message without its errno prefix."""
    if isinstance(error, OSError) and error.strerror:
        text = error.strerror + (f": {error.filename}" if error.filename else "")
    else:
        text = str(error)
    return " ".join(text.split())


def _add_bench_parser(sub) -> None:
    """The `bench` command's flags."""
    p = sub.add_parser("bench", help="env throughput vs raw MuJoCo and torchrl GymEnv")
    p.add_argument("--sizes", type=_sizes, default=(16, 64, 256), help="env counts, e.g. 16,64,256")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--seconds", type=float, default=1.5, help="seconds per measurement")
    p.add_argument("--no-gym", action="store_true", help="skip the GymEnv baseline")
    p.add_argument("--results", default=None, help="write the table into this RESULTS.md")
    p.add_argument("--tasks", type=_tasks, default=(), help="instead: each task's env rate vs the plain env, "
                   "at the first of --sizes, e.g. direction,steering,reach")
    p.set_defaults(func=_bench)


def _add_tasks_parser(sub) -> None:
    """The `tasks` command's flags."""
    p = sub.add_parser("tasks", help="the tasks `train` takes, with their goal and success rule")
    p.set_defaults(func=_list_tasks)


def _add_prompts_parser(sub) -> None:
    """The `prompts` command's flags."""
    p = sub.add_parser("prompts", help="the text prompts whose embeddings ship (others need the [text] extra)")
    p.set_defaults(func=_list_prompts)


def _add_pretrain_expert_parser(sub) -> None:
    """The `pretrain-expert` command's flags."""
    p = sub.add_parser("pretrain-expert", help="stage 1 of BFM pretraining: the tracking expert, by PPO")
    p.add_argument("--run-dir", default="runs/expert")
    p.add_argument("--frames", type=POSITIVE, default=30_000_000)
    p.add_argument("--envs", type=POSITIVE, default=64)
    p.add_argument("--horizon", type=POSITIVE, default=32, help="steps per env per rollout")
    p.add_argument("--epochs", type=POSITIVE, default=4)
    p.add_argument("--minibatch", type=POSITIVE, default=512)
    p.add_argument("--hidden", type=int, nargs="+", default=[512, 256])
    p.add_argument("--clips", nargs="+", default=None, help="train on these clips (and their mirrors) only")
    p.add_argument("--motion", default=None, help="motion set folder (default: the shipped core set; "
                   "tasktokens/data/motions_v2 is set v2)")
    p.add_argument("--init", default=None, help="warm start: a stage-1 checkpoint whose weights start a new run")
    p.add_argument("--fixed-log-std", type=float, default=None, metavar="LOG_STD",
                   help="hold the expert's exploration log-std here instead of learning it (-2.9: the noise a "
                        "BFM's students are rolled out under, which a learned sigma narrows below)")
    p.add_argument("--actuation", default=DEFAULT_ACTUATION, choices=ACTUATION_NAMES,
                   help="the PD gains and action scale (assets/humanoid.py): 'amp' asks about AMP's torque per unit "
                        "of action, 'deepmimic' (every shipped checkpoint's) 1.7-4x it; the checkpoint records it")
    p.add_argument("--resync", action="store_true",
                   help="an episode that drifts goes on from the library frame nearest its pose instead of ending "
                        "(it still ends on a fall, or when no frame is that near): under held noise the expert then "
                        "learns to stay up and carry on, not only to keep to the clip's exact path")
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--checkpoint-minutes", type=float, default=3.0)
    p.add_argument("--threads", type=NON_NEGATIVE, default=0, help=THREADS_HELP)
    p.add_argument("--seed", type=int, default=0)
    _add_resume_flags(p)
    p.set_defaults(func=_pretrain_expert)


def _add_pretrain_distill_parser(sub) -> None:
    """The `pretrain-distill` command's flags."""
    p = sub.add_parser("pretrain-distill", help="stage 2 of BFM pretraining: DAgger from the expert into the BFM")
    p.add_argument("--expert", default="runs/expert/checkpoint.pt", help="the stage-1 checkpoint")
    p.add_argument("--expert-hidden", type=int, nargs="+", default=None,
                   help="the expert's hidden layers, for a checkpoint that does not record them (default 512 256)")
    p.add_argument("--specialist", action="append", default=[], metavar="CLIP[,CLIP...]=CHECKPOINT",
                   help="label these clips and their mirrors with this stage-1 checkpoint instead (repeatable)")
    p.add_argument("--init", default=None,
                   help="warm start: a BFM (another run's student.pt) whose weights start a new run, e.g. on more clips")
    p.add_argument("--run-dir", default="runs/distill")
    p.add_argument("--frames", type=POSITIVE, default=5_000_000)
    p.add_argument("--envs", type=POSITIVE, default=64)
    p.add_argument("--horizon", type=POSITIVE, default=32)
    p.add_argument("--epochs", type=POSITIVE, default=2)
    p.add_argument("--minibatch", type=POSITIVE, default=512)
    p.add_argument("--expert-warmup-frames", type=NON_NEGATIVE, default=300_000,
                   help="frames over which the expert's action is executed with a share falling from 1 to 0")
    p.add_argument("--lr-decay-frames", type=NON_NEGATIVE, default=0,
                   help="anneal the learning rate linearly to 0 over the last this many of --frames (0: constant)")
    p.add_argument("--rollout-log-std", type=_finite_log_std, default=None,
                   help="execute the student's action plus Gaussian noise of this log-std (default: its mean)")
    p.add_argument("--noise-ramp-start", type=NON_NEGATIVE, default=0, help="frame at which the rollout noise starts ramping in")
    p.add_argument("--noise-ramp-frames", type=NON_NEGATIVE, default=0,
                   help="frames over which the rollout noise ramps from 0 to --rollout-log-std (0: all at once)")
    p.add_argument("--rollout-latent", default="posterior", choices=["posterior", "prior"],
                   help="the latent the student acts on in rollouts: the posterior's with a per-episode noise "
                        "(the reference's DAgger) or z = mu_prior")
    p.add_argument("--kl-free-nats", type=_non_negative_float, default=0.0,
                   help="free bits: a sample's KL is not penalised below this many nats (0: always)")
    p.add_argument("--prior-action-weight", type=_non_negative_float, default=0.0, metavar="W",
                   help="add W x the MSE of the action decoded from z = mu_prior, the latent inference acts on "
                        "(0: the posterior's action alone, as MaskedMimic)")
    p.add_argument("--jc-pattern", type=_probability, default=0.0, metavar="P",
                   help="the share of episodes conditioned as the tasks' J.C. priors do (the t+10 pelvis and root "
                        "velocity, the far pelvis) instead of by MaskedMimic's random masks")
    p.add_argument("--walk-prompts", type=_probability, default=0.0, metavar="P",
                   help="the share of locomotion episodes conditioned by Direction's hand-made walking prompt "
                        "fitted to the clip (its speed and direction over the next second) instead of its own future")
    p.add_argument("--ask-prompts", type=_probability, default=0.0, metavar="P",
                   help="the share of locomotion episodes conditioned by Direction's walking prompt for a drawn goal "
                        "(any direction, 0-6 m/s), the reference moved every 10 steps to the library frame near the "
                        "body whose next second travels as asked (motion matching)")
    p.add_argument("--ask-speed-cap", type=_positive_float, default=None, metavar="M/S",
                   help="the fastest travel the ask matcher looks for, while the prompt still asks its own speed "
                        "(default: the ask's)")
    p.add_argument("--leash", type=_positive_float, default=None, metavar="M",
                   help="drag the reference after a rollout whose pelvis lags it by more than M metres horizontally, "
                        "so that drifting rollouts go on (default: they end on the drift rule)")
    p.add_argument("--drift", type=_positive_float, default=None, metavar="M",
                   help="end an episode when a body is farther than M metres from its reference (default 0.25, "
                        "stage 1's rule)")
    p.add_argument("--resync", action="store_true",
                   help="a rollout that drifts goes on from the library frame nearest its pose, turned and shifted onto "
                        "it, instead of ending (it still ends on a fall or when no frame is that near)")
    p.add_argument("--motion", default=None, help="motion set folder (default: the shipped core set)")
    p.add_argument("--clips", nargs="+", default=None,
                   help="distill on these clips (and their mirrors) only: those the labellers track")
    p.add_argument("--paper", action="store_true", help="the paper-size BFM (a GPU config)")
    p.add_argument("--checkpoint-minutes", type=float, default=3.0)
    p.add_argument("--threads", type=NON_NEGATIVE, default=0, help=THREADS_HELP)
    p.add_argument("--seed", type=int, default=0)
    _add_resume_flags(p)
    p.set_defaults(func=_pretrain_distill)


def _add_train_parser(sub) -> None:
    """The `train` command's flags."""
    p = sub.add_parser("train", help="train a Task Token (or a baseline) on a task")
    p.add_argument("--task", required=True, choices=TRAINABLE_TASKS, help="one of the paper's tasks (`tasktokens tasks` lists them)")
    p.add_argument("--method", default="task_tokens", choices=METHODS)
    p.add_argument("--bfm", default=None, help="BFM checkpoint (default: the shipped one)")
    p.add_argument("--priors", default="jc", choices=["none", "jc", "text", "jc+text"])
    p.add_argument("--paper", action="store_true", help="the paper's settings (1024 envs; a GPU config)")
    p.add_argument("--envs", type=POSITIVE, default=None, help="training envs (default: the config's, 64 on CPU)")
    p.add_argument("--frames", type=POSITIVE, default=None, help="frames to train (default: the config's, 5M on CPU)")
    p.add_argument("--run-dir", default=None, help="default: runs/TASK_METHOD")
    p.add_argument("--threads", type=NON_NEGATIVE, default=0, help=THREADS_HELP)
    p.add_argument("--device", type=_device, default="cpu",
                   help="where the networks live and the update runs (cpu, cuda, cuda:1); the envs stay on the CPU")
    p.add_argument("--collector-workers", type=POSITIVE, default=1,
                   help="processes stepping the envs (torchrl's MultiSyncCollector), each an equal share of --envs; "
                        "for machines with more cores than this one's 2")
    p.add_argument("--seed", type=NON_NEGATIVE, default=0)
    p.add_argument("--eval-every", type=POSITIVE, default=None, help="frames between evaluations (default: the config's)")
    p.add_argument("--eval-envs", type=POSITIVE, default=None, help="envs of the 300-step evaluation (default: the config's)")
    p.add_argument("--lr", type=float, default=None, help="the actor's learning rate: the task encoder's, with "
                                                          "finetune also the BFM's (default: the config's, 1e-4 on CPU)")
    p.add_argument("--critic-lr", type=float, default=None, help="the critic's learning rate (default: the config's)")
    p.add_argument("--bfm-log-std", default=argparse.SUPPRESS, type=_log_std, metavar="LOG_STD|bfm",
                   help="exploration noise of the BFM actors (default: the config's; bfm: the BFM's own sigma)")
    p.add_argument("--wandb", action="store_true", help="also log to Weights & Biases (offline without network)")
    _add_resume_flags(p)
    p.set_defaults(func=_train)


def _policy_flags(p: argparse.ArgumentParser) -> None:
    """The flags every command that runs a trained policy shares."""
    p.add_argument("--bfm", default=None, help="BFM checkpoint (default: the one trained with / shipped)")
    p.add_argument("--seed", type=int, default=0)


def _add_eval_parser(sub) -> None:
    """The `eval` command's flags."""
    p = sub.add_parser("eval", help="success rate of a trained policy on the 300-step eval env")
    p.add_argument("checkpoint", nargs="*", help="tasktokens train checkpoints; several (one method's "
                                                 "seeds) also give their mean and std")
    p.add_argument("--jc", default=None, metavar="TASK", help="instead: the J.C.-only baseline on TASK")
    _policy_flags(p)
    p.add_argument("--envs", type=POSITIVE, default=64, help="eval envs (each one 300-step episode)")
    p.add_argument("--out", default=None, help="write the figures as JSON")
    p.set_defaults(func=_eval)


def _add_sweep_parser(sub) -> None:
    """The `sweep` command's flags."""
    p = sub.add_parser("sweep", help="policies' success over friction x gravity scales (OOD), one plot")
    p.add_argument("checkpoint", nargs="*", help="tasktokens train checkpoints: one line each")
    p.add_argument("--jc", default=None, metavar="TASK", help="also: the J.C.-only baseline on TASK")
    _policy_flags(p)
    p.add_argument("--envs", type=POSITIVE, default=64, help="eval envs (each one 300-step episode)")
    p.add_argument("--friction", type=_factors, default=(0.4, 0.6, 0.8, 1.0, 1.2))
    p.add_argument("--gravity", type=_factors, default=(1.0, 1.25, 1.5))
    p.add_argument("--out", default="runs/sweep", help="directory for sweep.csv/json/png")
    p.set_defaults(func=_sweep)


def _add_render_parser(sub) -> None:
    """The `render` command's flags."""
    p = sub.add_parser("render", help="a headless MP4 of a policy on its task, goal drawn")
    p.add_argument("checkpoint", nargs="?", default=None, help="a tasktokens train checkpoint")
    p.add_argument("--jc", default=None, metavar="TASK", help="instead: the J.C.-only baseline on TASK")
    _policy_flags(p)
    p.add_argument("out", help="the .mp4 to write")
    p.add_argument("--steps", type=POSITIVE, default=300)
    p.set_defaults(func=_render)


def _export_policy(args: argparse.Namespace) -> None:
    from tasktokens.training.ppo import export_policy

    out = export_policy(args.checkpoint, args.out)
    print(f"wrote {out} ({out.stat().st_size / 2**20:.1f} MB; {args.checkpoint}: "
          f"{Path(args.checkpoint).stat().st_size / 2**20:.1f} MB)")


def _add_export_policy_parser(sub) -> None:
    """The `export-policy` command's flags."""
    p = sub.add_parser("export-policy", help="a trained policy alone (no critic, optimiser or env state): "
                                             "what eval, sweep and render load, a fifth of the checkpoint")
    p.add_argument("checkpoint", help="a `tasktokens train` or `pretrain-expert` checkpoint")
    p.add_argument("out", help="the policy file to write")
    p.set_defaults(func=_export_policy)


def _add_table_parser(sub) -> None:
    """The `table` command's flags."""
    p = sub.add_parser("table", help="the paper's table: task x method x seed cells at one frame budget, "
                                     "resumable, then TABLE.md and convergence plots")
    p.add_argument("--tasks", type=_csv(TRAINABLE_TASKS), default=list(TRAINABLE_TASKS))
    p.add_argument("--methods", type=_csv(EVAL_METHODS), default=list(EVAL_METHODS))
    p.add_argument("--seeds", type=POSITIVE, default=3, help="seeds of Task Tokens and PPO")
    p.add_argument("--other-seeds", type=POSITIVE, default=1, help="seeds of fine-tune and J.C.-only")
    p.add_argument("--frames", type=POSITIVE, default=2_000_000, help="training frames of every learning cell")
    p.add_argument("--eval-envs", type=POSITIVE, default=256, help="final evaluation windows per cell (at least)")
    p.add_argument("--bfm", default=None, help="BFM checkpoint (default: the shipped one)")
    p.add_argument("--root", default="reference_runs/table", help="one run directory per cell below it")
    p.add_argument("--out", default="reference_runs/TABLE.md")
    p.add_argument("--nice", type=NON_NEGATIVE, default=10, help="lower the process's priority by this much (0: not)")
    p.add_argument("--threads", type=NON_NEGATIVE, default=0, help=THREADS_HELP)
    p.add_argument("--aggregate-only", action="store_true", help="only read the cells done so far and write the table "
                   "(every run writes all the cells under --root, not only the asked ones)")
    p.set_defaults(func=_table)


def _add_plot_parser(sub) -> None:
    """The `plot` command's flags."""
    p = sub.add_parser("plot", help="success and return vs frames of training runs, in one PNG")
    p.add_argument("runs", nargs="+", help="run directories, optionally LABEL=DIR; LABEL=DIR,DIR,... draws "
                                           "the runs' (seeds') mean with a +-1 std band")
    p.add_argument("--out", default="runs/curves.png")
    p.add_argument("--title", default="")
    p.add_argument("--baseline", action="append", default=[], metavar="LABEL=EVAL_JSON",
                   help="a `tasktokens eval --out` result drawn as a dashed success line (repeatable)")
    p.set_defaults(func=_plot)


def _add_eval_tracking_parser(sub) -> None:
    """The `eval-tracking` command's flags."""
    p = sub.add_parser("eval-tracking", help="per-clip tracking success of a BFM, a stage-1 expert, or the BFM "
                                             "in a task_tokens/finetune checkpoint (forgetting)")
    p.add_argument("checkpoint")
    p.add_argument("--out", default=None, help="write the report as JSON here")
    p.add_argument("--bfm", default=None, help="for a task checkpoint: the BFM it was trained against "
                                               "(default: the one it names)")
    p.add_argument("--steps", type=POSITIVE, default=None, help="steps per clip (default 300: 10 s)")
    p.add_argument("--motion", default=None, help="motion set folder (default: the shipped core set)")
    p.add_argument("--latent", default="prior", choices=["prior", "posterior"],
                   help="a BFM acts on its prior's latent (as inference does) or on the posterior's mean, which "
                        "sees the clip's unmasked future (as distillation's rollouts do): the gap is what the "
                        "prior has not learnt")
    p.add_argument("--expert-hidden", type=int, nargs="+", default=None,
                   help="the expert's hidden layers, for a checkpoint that does not record them (default 512 256)")
    p.set_defaults(func=_eval_tracking)


def main(argv: list[str] | None = None) -> None:
    from tasktokens.checkpoints import RunDirInUse

    expected = (ValueError, OSError, RunDirInUse, ImportError)  # bad input, busy or unwritable dirs, full disks
    parser = argparse.ArgumentParser(prog="tasktokens", description="Task Tokens on a MuJoCo humanoid")
    parser.add_argument("--debug", action="store_true", help="show the traceback of a failure")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_bench_parser(sub)
    _add_tasks_parser(sub)
    _add_prompts_parser(sub)
    _add_pretrain_expert_parser(sub)
    _add_pretrain_distill_parser(sub)
    _add_train_parser(sub)
    _add_eval_parser(sub)
    _add_sweep_parser(sub)
    _add_render_parser(sub)
    _add_export_policy_parser(sub)
    _add_table_parser(sub)
    _add_plot_parser(sub)
    _add_eval_tracking_parser(sub)
    args = parser.parse_args(argv)
    os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")  # torchrl's INFO lines (storage sizes) are not for users
    logging.getLogger("torchrl").setLevel(os.environ["RL_LOGGING_LEVEL"])  # in case torchrl is imported already
    try:
        _writable(getattr(args, "out", None))
        args.func(args)
    except Exception as e:
        stop = interrupt_behind(e)
        if stop is not None:  # a SIGTERM or Ctrl-C that torchrl's cleanup turned into another error
            raise stop from None
        if args.debug or not isinstance(e, expected):
            raise
        print(f"tasktokens {args.command}: {_one_line(e)} (tasktokens --debug {args.command} ... shows the traceback)",
              file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main(sys.argv[1:])
