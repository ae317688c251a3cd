"""Training loops the examples and the CLI call."""

from collections.abc import Iterator
from contextlib import contextmanager

import torch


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


def require_at_least(config, names: tuple[str, ...], minimum: int = 1) -> None:
    """Refuse a config whose named fields are below `minimum`, naming the field."""
    for name in names:
        if getattr(config, name) < minimum:
            raise ValueError(f"{type(config).__name__}.{name} must be >= {minimum}, got {getattr(config, name)}")
