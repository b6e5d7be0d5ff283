"""Simulation: MuJoCo scenes from models/, Pinocchio kinematics, twist-to-joint mapping, the
dm_control task. Rendering is off-screen; EGL is chosen here before dm_control is imported,
because dm_control fixes its OpenGL backend at import time."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
