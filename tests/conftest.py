import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before any mujoco import; no display here

import numpy as np
import pytest


@pytest.fixture(scope="session")
def twin():
    from twin import Twin

    return Twin()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
