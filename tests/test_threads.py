"""The default thread count of a command (--threads 0): the cores that are not busy at start."""

import os

import pytest
import torch

from tasktokens.training import idle_cores, set_threads


@pytest.mark.parametrize("load, expected", [(0.05, 2), (0.9, 1), (1.2, 1), (6.0, 1)])
def test_the_default_leaves_the_busy_cores_alone(monkeypatch, load, expected):
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.setattr(os, "getloadavg", lambda: (load, load, load))
    assert idle_cores() == expected


def test_without_a_load_average_every_core_is_taken(monkeypatch):
    def unavailable():
        raise OSError("no load average")

    monkeypatch.setattr(os, "cpu_count", lambda: 4)
    monkeypatch.setattr(os, "getloadavg", unavailable)
    assert idle_cores() == 4


def test_a_given_count_wins_over_the_default(monkeypatch):
    before = torch.get_num_threads()
    monkeypatch.setattr(os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    try:
        assert set_threads(1) == 1 and torch.get_num_threads() == 1
        assert set_threads(0) == (os.cpu_count() or 1) == torch.get_num_threads()
    finally:
        torch.set_num_threads(before)
