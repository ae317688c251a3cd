import pytest
import torch

from tasktokens.checkpoints import atomic_save, save_at_exit


def _sigterm():
    raise SystemExit("stopped by signal 15")


def _ctrl_c():
    raise KeyboardInterrupt


@pytest.mark.parametrize("stop", [_sigterm, _ctrl_c, "stop_inside_a_library"])
def test_a_stopped_block_saves(stop, request):
    stop = request.getfixturevalue(stop) if isinstance(stop, str) else stop
    saved = []
    with pytest.raises((SystemExit, KeyboardInterrupt, RuntimeError)):
        with save_at_exit(lambda: saved.append(1)):
            stop()
    assert saved == [1]


def test_a_finished_block_saves_and_a_failed_one_does_not():
    saved = []
    with save_at_exit(lambda: saved.append("done")):
        pass
    with pytest.raises(ValueError):
        with save_at_exit(lambda: saved.append("broken")):
            raise ValueError("NaN in the weights")
    assert saved == ["done"]


def test_atomic_save_leaves_no_temporary_file(tmp_path):
    atomic_save({"x": torch.ones(2)}, tmp_path / "c.pt")
    assert torch.load(tmp_path / "c.pt")["x"].sum() == 2 and list(tmp_path.iterdir()) == [tmp_path / "c.pt"]
