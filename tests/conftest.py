import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; read when mujoco is first imported

import pytest  # noqa: E402

from tasktokens.envs import MotionLibrary  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def _run_outside_the_repo(tmp_path_factory):
    """MuJoCo appends warnings to MUJOCO_LOG.TXT in the working directory: keep it out of the repo."""
    cwd = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("run"))
    yield
    os.chdir(cwd)


@pytest.fixture(scope="session")
def motion():
    """The shipped motion library, loaded once for the whole run."""
    return MotionLibrary()


@pytest.fixture(scope="session")
def tiny_bfm_path(tmp_path_factory):
    """A tiny random BFM, saved as a checkpoint: what scripts and commands take as --bfm."""
    import torch

    from tasktokens.modules import BFMConfig, BehaviorFoundationModel, save_bfm

    torch.manual_seed(0)
    config = BFMConfig.tiny()
    path = tmp_path_factory.mktemp("bfm") / "tiny_bfm.pt"
    save_bfm(BehaviorFoundationModel(config), path)
    return path


@pytest.fixture(scope="session")
def tiny_amp_bfm_path(tmp_path_factory):
    """A tiny random BFM of the amp actuation (assets/humanoid.py), as a distillation on it saves one."""
    import torch

    from tasktokens.modules import BFMConfig, BehaviorFoundationModel, save_bfm

    torch.manual_seed(0)
    model = BehaviorFoundationModel(BFMConfig.tiny())
    model.actuation = "amp"
    path = tmp_path_factory.mktemp("bfm") / "tiny_amp_bfm.pt"
    save_bfm(model, path)
    return path


@pytest.fixture
def cli_fails(capsys):
    """`cli_fails(argv, pattern)`: the command exits with code 2 and one stderr line matching pattern."""
    import re

    from tasktokens.cli import main

    def fails(argv: list[str], pattern: str) -> str:
        capsys.readouterr()
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        err = capsys.readouterr().err
        assert exit_info.value.code == 2, (exit_info.value.code, err)
        assert re.search(pattern, err), err
        assert "Traceback" not in err
        return err

    return fails


def _stop_turned_into_another_error(*args, **kwargs) -> None:
    try:
        raise SystemExit("stopped by signal 15")  # what stopping.stop_on_sigterm raises
    except SystemExit:  # torchrl's loss, on its way out of the interrupted call
        raise RuntimeError("Converting a tensordict to boolean value is not permitted")


@pytest.fixture
def stop_inside_a_library():
    """A callable (any arguments) that stops as SIGTERM does inside torchrl: the SystemExit turned
    into a RuntimeError by the library's cleanup, the stop left as its context."""
    return _stop_turned_into_another_error
