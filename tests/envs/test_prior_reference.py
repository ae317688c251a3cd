"""Every task's prior tokens over 100 steps, against arrays saved before the priors moved into
their tasks (tests/data/priors_reference.npz): the refactor changed where the code lives, not
what it computes.

    python tests/envs/test_prior_reference.py   # rewrites the arrays (only when a prior is meant to change)
"""

from pathlib import Path

import numpy as np
import pytest
import torch

from tasktokens.envs import make_env
from tasktokens.envs.priors import TARGET_MASK, TARGET_SLOTS, TARGETS, TEXT, TEXT_MASK

REFERENCE = Path(__file__).resolve().parents[1] / "data" / "priors_reference.npz"
TASKS = ("direction", "steering", "reach", "strike", "long_jump", "tracking")
KEYS = {"targets": TARGETS, "target_slots": TARGET_SLOTS, "target_mask": TARGET_MASK, "text": TEXT,
        "text_mask": TEXT_MASK}
STEPS = 100


def prior_arrays(task: str) -> dict[str, np.ndarray]:
    """The prior entries of 2 envs over STEPS steps of seeded random actions, jc+text mode."""
    env = make_env(task, 2, seed=0, priors="jc+text")
    generator = torch.Generator().manual_seed(0)
    td = env.reset()
    out = {name: [] for name in KEYS}
    for _ in range(STEPS):
        for name, key in KEYS.items():
            out[name].append(td[key].numpy().copy())
        action = 0.3 * (torch.rand(2, 28, generator=generator) * 2 - 1)
        _, td = env.step_and_maybe_reset(td.set("action", action))
    return {f"{task}/{name}": np.stack(values) for name, values in out.items()}


@pytest.mark.parametrize("task", TASKS)
def test_priors_are_those_saved_before_the_refactor(task):
    saved = np.load(REFERENCE)
    for name, array in prior_arrays(task).items():
        np.testing.assert_allclose(array, saved[name], rtol=0, atol=1e-5, err_msg=name)


if __name__ == "__main__":
    arrays = {}
    for task in TASKS:
        arrays.update(prior_arrays(task))
    np.savez_compressed(REFERENCE, **arrays)
    print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size / 1e3:.0f} kB)")
