"""The `tasktokens` command: a thin layer over the Python API."""

from __future__ import annotations

import argparse
import sys
import time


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
        command = (f"tasktokens bench --tasks {','.join(args.tasks)} --sizes {n} --rounds {args.rounds} "
                   f"--seconds {args.seconds} --results {args.results}")
        details = (f"medians of {args.rounds} alternating rounds; each task's goal, reward, success and "
                   "observation work against the plain env (the upright task)")
        bench.write_results(args.results, "task_overhead",
                            "Task overhead (bare HumanoidEnv steps/s with each task, random actions)",
                            command, details, time.perf_counter() - start, table)
        print(f"wrote {args.results}")


def _bench(args: argparse.Namespace) -> None:
    from tasktokens import bench

    if args.rounds < 1 or args.seconds <= 0:
        raise SystemExit("--rounds must be >= 1 and --seconds > 0")
    if args.tasks:
        return _bench_tasks(args)
    start = time.perf_counter()
    rows = bench.run(args.sizes, rounds=args.rounds, seconds=args.seconds, gym=not args.no_gym)
    table = bench.format_table(rows)
    print(table)
    if args.results:
        command = (f"tasktokens bench --sizes {','.join(map(str, args.sizes))} --rounds {args.rounds} "
                   f"--seconds {args.seconds} --results {args.results}{' --no-gym' if args.no_gym else ''}")
        details = (
            f"medians of {args.rounds} alternating rounds of {args.seconds} s each. Raw = `mujoco.batch` / "
            "`mujoco.rollout` stepping the same model with the same threads and 4 substeps, no Python beyond "
            "the controls (HumanoidEnv / raw divides by the faster of the two). HumanoidEnv (bare, and as "
            "make_env returns it with StepCounter and RewardSum) is stepped as a torchrl collector steps it "
            "(`step_and_maybe_reset`, with partial resets of the envs that fell, which under random actions "
            "happens at nearly every step)"
        )
        bench.write_results(args.results, "env_throughput", "Env throughput (control steps/s, random actions)",
                            command, details, time.perf_counter() - start, table)
        print(f"wrote {args.results}")


def _stop_on_sigterm() -> None:
    """Turn SIGTERM (what `kill` and session ends send) into SystemExit, so that training loops
    run their `finally` and write a last checkpoint."""
    import signal

    def stop(signum, frame):
        raise SystemExit(f"stopped by signal {signum}")

    signal.signal(signal.SIGTERM, stop)


def _pretrain_expert(args: argparse.Namespace) -> None:
    import torch

    _stop_on_sigterm()
    from tasktokens.envs import make_env
    from tasktokens.modules.expert import make_tracking_critic, make_tracking_expert
    from tasktokens.training.ppo import PPOConfig, train_ppo

    if args.threads:
        torch.set_num_threads(args.threads)
    env = make_env("tracking", args.envs, seed=args.seed)
    hidden = tuple(args.hidden)
    actor, critic = make_tracking_expert(env, hidden), make_tracking_critic(env, hidden)
    config = PPOConfig(total_frames=args.frames, frames_per_batch=args.envs * args.horizon, epochs=args.epochs,
                       minibatch=args.minibatch, lr=args.lr, seed=args.seed, checkpoint_minutes=args.checkpoint_minutes)
    result = train_ppo(env, actor, critic, config, args.run_dir, resume=not args.restart)
    print({k: round(v, 4) if isinstance(v, float) else v for k, v in result.items()})


def _pretrain_distill(args: argparse.Namespace) -> None:
    import torch

    from tasktokens.envs import make_env
    from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel
    from tasktokens.modules.expert import make_tracking_expert
    from tasktokens.training.distill import DistillConfig, distill

    _stop_on_sigterm()
    if args.threads:
        torch.set_num_threads(args.threads)
    env = make_env("tracking", args.envs, seed=args.seed, priors="jc+text")
    expert = make_tracking_expert(env, tuple(args.expert_hidden))
    record = torch.load(args.expert, weights_only=False)
    expert.load_state_dict(record["actor"])
    student = BehaviorFoundationModel(BFMConfig.paper() if args.paper else BFMConfig())
    config = DistillConfig(total_frames=args.frames, steps_per_iteration=args.horizon, epochs=args.epochs,
                           minibatch=args.minibatch, seed=args.seed, checkpoint_minutes=args.checkpoint_minutes)
    result = distill(env, expert, student, config, args.run_dir, resume=not args.restart)
    print({k: round(v, 4) if isinstance(v, float) else v for k, v in result.items()})


def _eval_tracking(args: argparse.Namespace) -> None:
    import json

    import torch

    from tasktokens.envs import MotionLibrary, make_env
    from tasktokens.training import evaluate as ev

    record = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    motion = MotionLibrary()
    if "actor" in record:  # a stage-1 expert checkpoint
        from tasktokens.modules.expert import make_tracking_expert

        expert = make_tracking_expert(make_env("tracking", 1, motion=motion), tuple(args.expert_hidden))
        expert.load_state_dict(record["actor"])
        runs = {"expert": ev.evaluate_tracking(ev.expert_policy(expert), motion)}
        zero_shot = None
    else:
        from tasktokens.modules.bfm import load_bfm

        bfm = load_bfm(args.checkpoint)
        runs = {c: ev.evaluate_tracking(ev.bfm_policy(bfm, c), motion) for c in ("full", "sparse")}
        zero_shot = ev.zero_shot_walk(bfm)
    report = {"checkpoint": str(args.checkpoint), "per_clip": runs,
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


def _train(args: argparse.Namespace) -> None:
    from dataclasses import replace

    import torch

    from tasktokens.training.task_tokens import TaskTokensConfig, train_task

    _stop_on_sigterm()
    if args.threads:
        torch.set_num_threads(args.threads)
    config = TaskTokensConfig.paper() if args.paper else TaskTokensConfig()
    if args.envs:
        config = replace(config, num_envs=args.envs, ppo=replace(config.ppo, frames_per_batch=args.envs * 32))
    if args.frames:
        config = replace(config, ppo=replace(config.ppo, total_frames=args.frames))
    config = replace(config, priors=args.priors)
    run_dir = args.run_dir or f"runs/{args.task}_{args.method}"
    result = train_task(args.task, args.method, run_dir, config, bfm_path=args.bfm, seed=args.seed,
                        resume=not args.restart)
    print({k: round(v, 4) if isinstance(v, float) else v for k, v in result.items()})


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="tasktokens", description="Task Tokens on a MuJoCo humanoid")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("bench", help="env throughput vs raw MuJoCo and torchrl GymEnv")
    p.add_argument("--sizes", type=_sizes, default=(16, 64, 256), help="env counts, e.g. 16,64,256")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--seconds", type=float, default=1.5, help="seconds per measurement")
    p.add_argument("--no-gym", action="store_true", help="skip the GymEnv baseline")
    p.add_argument("--results", default=None, help="write the table into this RESULTS.md")
    p.add_argument("--tasks", type=_tasks, default=(), help="instead: each task's env rate vs the plain env, "
                   "at the first of --sizes, e.g. direction,steering,reach")
    p.set_defaults(func=_bench)
    p = sub.add_parser("pretrain-expert", help="stage 1 of BFM pretraining: the tracking expert, by PPO")
    p.add_argument("--run-dir", default="runs/expert")
    p.add_argument("--frames", type=int, default=30_000_000)
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--horizon", type=int, default=32, help="steps per env per rollout")
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--minibatch", type=int, default=512)
    p.add_argument("--hidden", type=int, nargs="+", default=[512, 256])
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--checkpoint-minutes", type=float, default=3.0)
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--restart", action="store_true", help="ignore an existing checkpoint")
    p.set_defaults(func=_pretrain_expert)
    p = sub.add_parser("pretrain-distill", help="stage 2 of BFM pretraining: DAgger from the expert into the BFM")
    p.add_argument("--expert", default="runs/expert/checkpoint.pt", help="the stage-1 checkpoint")
    p.add_argument("--expert-hidden", type=int, nargs="+", default=[512, 256])
    p.add_argument("--run-dir", default="runs/distill")
    p.add_argument("--frames", type=int, default=5_000_000)
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--horizon", type=int, default=32)
    p.add_argument("--epochs", type=int, default=2)
    p.add_argument("--minibatch", type=int, default=512)
    p.add_argument("--paper", action="store_true", help="the paper-size BFM (a GPU config)")
    p.add_argument("--checkpoint-minutes", type=float, default=3.0)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--restart", action="store_true")
    p.set_defaults(func=_pretrain_distill)
    p = sub.add_parser("train", help="train a Task Token (or a baseline) on a task")
    p.add_argument("--task", required=True, choices=["direction", "steering", "reach", "strike", "long_jump"])
    p.add_argument("--method", default="task_tokens", choices=["task_tokens", "finetune", "ppo"])
    p.add_argument("--bfm", default=None, help="BFM checkpoint (default: the shipped one)")
    p.add_argument("--priors", default="jc", choices=["none", "jc", "text", "jc+text"])
    p.add_argument("--paper", action="store_true", help="the paper's settings (1024 envs; a GPU config)")
    p.add_argument("--envs", type=int, default=0)
    p.add_argument("--frames", type=int, default=0)
    p.add_argument("--run-dir", default=None)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--restart", action="store_true")
    p.set_defaults(func=_train)
    p = sub.add_parser("eval-tracking", help="per-clip tracking success of a BFM (or stage-1 expert) checkpoint")
    p.add_argument("checkpoint")
    p.add_argument("--out", default=None, help="write the report as JSON here")
    p.add_argument("--expert-hidden", type=int, nargs="+", default=[512, 256])
    p.set_defaults(func=_eval_tracking)
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except FileNotFoundError as e:
        raise SystemExit(f"tasktokens {args.command}: {e}") from None


if __name__ == "__main__":
    main(sys.argv[1:])
