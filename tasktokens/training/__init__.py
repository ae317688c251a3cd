"""Training loops the examples and the CLI call."""

import os
from collections.abc import Iterator
from contextlib import contextmanager

import torch


def idle_cores() -> int:
    """The cores not busy already: the core count less the 1-minute load average, at least 1.
    A torch pool wider than that fights the other jobs for the cores: beside one busy process on 2
    cores, a Task Tokens update took 6.7 s on 2 threads against 3.2 s on 1, and 2.2 s on 2 threads
    alone (benchmarks/thread_default.py). The average lags: a job started seconds ago barely shows."""
    cores = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except OSError:  # no load average on this platform
        return cores
    return max(1, min(cores, round(cores - load)))


def set_threads(threads: int) -> int:
    """A command's torch thread count (and so its env's MuJoCo threads): `threads`, or with 0 the
    idle cores; returns it."""
    count = threads or idle_cores()
    torch.set_num_threads(count)
    return count


@contextmanager
def one_torch_thread() -> Iterator[None]:
    """Run the block on one torch thread: a matmul split over several threads sums in another order,
    and over a 300-step rollout that last-bit difference can decide whether a clip is tracked, so
    evaluations run alike whatever thread count the process has (the physics is per simulation
    and does not depend on MuJoCo's thread count)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def module_device(module: torch.nn.Module) -> torch.device:
    """Where a network's parameters live (the CPU for one without any)."""
    return next(module.parameters(), torch.empty(0)).device


def require_at_least(config, names: tuple[str, ...], minimum: int = 1) -> None:
    """Refuse a config whose named fields are below `minimum`, naming the field."""
    for name in names:
        if getattr(config, name) < minimum:
            raise ValueError(f"{type(config).__name__}.{name} must be >= {minimum}, got {getattr(config, name)}")
