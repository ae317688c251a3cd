import pytest

from tasktokens.envs import MotionLibrary


@pytest.fixture(scope="session")
def motion():
    return MotionLibrary()
