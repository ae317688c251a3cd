"""Task evaluation as the paper reports it: the deterministic policy on the 300-step eval env.

Every env plays one episode from step 0 (one episode length); success is counted per evaluation
window (SPEC section 4: a segment of Direction/Steering/Reach, the episode of Strike and Long Jump)
over the windows that closed in those first episodes. An episode that ends early (Strike's box
down, fall or illegal hit; Long Jump's landing) counts once: the env's restarted episodes are not counted, or envs that
fail fast would weigh more than envs that play to the end.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tasktokens import keys
from tasktokens.training import module_device, one_torch_thread

EVAL_ENVS = 64


@torch.no_grad()
def evaluate_task(policy, env: EnvBase, steps: int | None = None, seed: int | None = None,
                  per_window: bool = False, naturalness=None) -> dict:
    """Success rate, windows counted, mean episode return, mean task error and fall rate (the share
    of episodes in which the humanoid fell at some step) of `policy` on `env`.

    `policy` is a TensorDictModule (an actor: run with its mean) or any callable td -> td that
    writes "action". `env` is a make_env(..., eval=True) env; `steps` defaults to its episode length.
    `seed` re-seeds the env first: evaluations repeated during training then face the same goals,
    so their differences are the policy's, and match a fresh env made with that seed.
    `per_window` adds each counted window's task goal at its last step ("window_goals", (W, goal))
    and its outcome ("window_success", (W,) bool), to break the rate down by goal (e.g. speed).
    Direction and Steering add "success_rate_1s": the same windows under the rule on the speed
    averaged over the last second (ours, beside the paper's per-step rule). With `naturalness` (a
    training.naturalness.NaturalnessReference), "naturalness" is the mean distance of the episodes'
    motion to the nearest motion of the clips (0: the clips' own).
    """
    base = env.base_env
    steps = steps if steps is not None else base.max_episode_steps
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if seed is not None:
        env.set_seed(seed)
    successes = windows = successes_1s = windows_1s = 0
    returns, errors, goals, outcomes, observations, observed = [], [], [], [], [], []
    td = env.reset()
    first = torch.ones(env.batch_size, dtype=torch.bool, device=env.device)  # still in its first episode
    fell = torch.zeros(env.batch_size, dtype=torch.bool, device=env.device)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(steps):
            if not first.any():
                break
            data, td = env.step_and_maybe_reset(_act(policy, td))
            nxt = data["next"]
            valid = nxt[keys.SUCCESS_VALID].squeeze(-1) & first
            windows += int(valid.sum())
            success = nxt[keys.SUCCESS].squeeze(-1) & valid
            successes += int(success.sum())
            if keys.SUCCESS_1S_VALID in nxt.keys(include_nested=True):  # Direction's and Steering's averaged rule
                valid_1s = nxt[keys.SUCCESS_1S_VALID].squeeze(-1) & first
                windows_1s += int(valid_1s.sum())
                successes_1s += int((nxt[keys.SUCCESS_1S].squeeze(-1) & valid_1s).sum())
            if per_window:
                goals.append(data[keys.TASK_GOAL][valid])
                outcomes.append(success[valid])
            errors.append(nxt[keys.TASK_ERROR].squeeze(-1)[first])
            if naturalness is not None:
                observations.append(nxt[keys.OBSERVATION].cpu())
                observed.append(first.cpu().clone())
            fell |= nxt[keys.FALLEN].squeeze(-1) & first
            done = nxt[keys.DONE].squeeze(-1) & first
            returns.append(nxt[keys.EPISODE_REWARD].squeeze(-1)[done])
            first &= ~done
    returns = torch.cat(returns)
    result = {
        "success_rate": successes / windows if windows else float("nan"),
        "windows": float(windows),
        "episode_return": float(returns.mean()) if returns.numel() else float("nan"),
        "task_error": float(torch.cat(errors).mean()),
        "fall_rate": float(fell.float().mean()),
    }
    if windows_1s:
        result["success_rate_1s"] = successes_1s / windows_1s
    if naturalness is not None:
        trajectory, alive = torch.stack(observations), torch.stack(observed)  # (T, N, 223), (T, N)
        result["naturalness"] = naturalness.score([trajectory[alive[:, i], i] for i in range(alive.shape[1])])
    if per_window:
        result["window_goals"], result["window_success"] = torch.cat(goals), torch.cat(outcomes)
    return result


def _act(policy, td: TensorDictBase) -> TensorDictBase:
    """The policy's step on its own device (the env's tensors moved there and its output back)."""
    device = module_device(policy) if isinstance(policy, torch.nn.Module) else td.device
    with one_torch_thread():  # the same figures whatever the process's thread count
        out = policy(td.to(device))
    if isinstance(out, TensorDictBase):
        out = out.to(td.device)
    if not isinstance(out, TensorDictBase):
        raise ValueError(f"the policy must return the TensorDict with {keys.ACTION!r} written, "
                         f"got {type(out).__name__}")
    if keys.ACTION not in out.keys():
        raise ValueError(f"the policy wrote no {keys.ACTION!r} entry")
    return out  # the env clips finite actions to its range itself


def seeds_summary(runs: list[dict]) -> dict:
    """One method's evaluations (its seeds) as the paper reports them: one run's figures, or the
    mean and the (population) std of the success rates with every run kept under "runs"."""
    if len(runs) == 1:
        return {k: v for k, v in runs[0].items() if k != "checkpoint"}
    rates = [r["success_rate"] for r in runs]
    mean = sum(rates) / len(rates)
    return {"success_rate": mean, "success_rate_std": (sum((r - mean) ** 2 for r in rates) / len(rates)) ** 0.5,
            "runs": runs}

