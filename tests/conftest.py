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
