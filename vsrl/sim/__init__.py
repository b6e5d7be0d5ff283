"""Simulation: MuJoCo scenes from models/, Pinocchio kinematics, twist-to-joint mapping, the
dm_control task. Rendering is off-screen; EGL is chosen here before dm_control is imported,
because dm_control fixes its OpenGL backend at import time."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
# Mesa's llvmpipe rasterises on one thread unless told otherwise: the render then leaves the
# second core of a small machine to the NN training pass and the log writer, which run on
# worker threads during the render. On 2 CPUs this made the 6.3 hybrid loop 19.0 ms per
# iteration against 24.0 ms with llvmpipe on 2 threads (docs/benchmarks.md). Read when the
# GL context is made, so it must be set before the first render.
os.environ.setdefault("LP_NUM_THREADS", "1")
