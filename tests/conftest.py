"""Shared fixtures. Rendering is off-screen through EGL (Mesa on these machines)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
