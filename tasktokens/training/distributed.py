"""Data-parallel learning over torch.distributed, for `torchrun --nproc-per-node K tasktokens ...`.

Each rank steps its own env batch with its own collector; every rank holds the same networks, whose
trainable parameters' gradients are averaged over the ranks before each optimiser step (what DDP
does, done by hand because torchrl's losses read the parameters functionally); the normalisers'
statistics are updated from every rank's batch, so they stay identical; rank 0 alone evaluates,
logs, draws the bar and writes checkpoints. With one process (no torchrun) every function here is a
no-op, and the loops run as before.
"""

from __future__ import annotations

import os
from collections.abc import Iterable

import torch
import torch.distributed as dist
from tensordict import TensorDict, TensorDictBase

RANK_SEED_STRIDE = 1_000_003  # each rank's envs and noise draw from their own seed


def init_from_env(backend: str = "gloo") -> None:
    """Join the process group torchrun describes (WORLD_SIZE > 1 in the environment); else nothing."""
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not dist.is_initialized():
        dist.init_process_group(backend)


def world() -> tuple[int, int]:
    """(this process's rank, the number of ranks); (0, 1) without a process group."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def is_leader() -> bool:
    return world()[0] == 0


def broadcast_module(module: torch.nn.Module) -> None:
    """Rank 0's parameters and buffers everywhere: the ranks start from the same networks."""
    if world()[1] == 1:
        return
    for tensor in [*module.parameters(), *module.buffers()]:
        dist.broadcast(tensor.data, src=0)


def average_gradients(params: Iterable[torch.Tensor]) -> None:
    """Each parameter's gradient, averaged over the ranks (a rank without one contributes zeros)."""
    size = world()[1]
    if size == 1:
        return
    for p in params:
        if p.grad is None:
            p.grad = torch.zeros_like(p)
        dist.all_reduce(p.grad)
        p.grad /= size


def gather_batch(data: TensorDictBase) -> TensorDictBase:
    """Every rank's batch (same shape on each), joined along the first dimension, on every rank."""
    size = world()[1]
    if size == 1:
        return data

    def gather(tensor: torch.Tensor) -> torch.Tensor:
        sent = tensor.to(torch.uint8) if tensor.dtype == torch.bool else tensor.contiguous()  # gloo has no bool
        parts = [torch.empty_like(sent) for _ in range(size)]
        dist.all_gather(parts, sent)
        return torch.cat(parts).to(tensor.dtype)

    out = TensorDict(batch_size=[data.batch_size[0] * size, *data.batch_size[1:]], device=data.device)
    for key in sorted(data.keys(include_nested=True, leaves_only=True), key=str):  # the same order on every rank
        out.set(key, gather(data.get(key)))
    return out


def barrier() -> None:
    if world()[1] > 1:
        dist.barrier()
