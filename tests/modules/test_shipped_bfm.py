"""The reference BFM that ships in the package: loads offline, frozen, with its evaluation."""

import json

import torch

from tasktokens.envs import make_env
from tasktokens.modules import load_bfm
from tasktokens.modules.bfm import bfm_inputs, content_hash, default_bfm_path


def test_the_shipped_bfm_loads_frozen_with_its_metrics(motion):
    bfm = load_bfm()
    assert bfm.frozen and not bfm.training
    assert not any(p.requires_grad for p in bfm.parameters())
    report = json.loads((default_bfm_path().parent / "metrics.json").read_text())
    assert report["hash"] == content_hash(bfm)  # the figures belong to these weights
    assert report["summary"]["full"] == {k: bfm.metrics["full"][k] for k in report["summary"]["full"]}
    assert report["training"]["distillation_frames"] == bfm.metrics["training"]["distillation_frames"] > 0
    td = make_env("tracking", 8, seed=0, priors="jc+text", motion=motion, actuation=bfm.actuation).reset()
    with torch.no_grad():
        action = bfm(**bfm_inputs(td))
    assert action.shape == (8, 28) and torch.isfinite(action).all()
