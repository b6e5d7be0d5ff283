"""Cost and fidelity of one control iteration on the paper's clock against the camera's.

`python -m vsrl.bench timebase` builds the arm scene on four clocks: the paper's (1 s per
iteration, 20 MuJoCo sub-steps of 50 ms), 0.04 s on 20 sub-steps of 2 ms (the old default),
the real-time tasks' 0.04 s on 40 sub-steps of 1 ms and, for reference, the paper's clock on
the old 2 ms physics step (500 sub-steps). For each
it times `env.step` with and without the wrist-camera render on the same per-iteration camera
steps, and measures how far the camera's displacement over one iteration is from the commanded
one (translation and rotation separately, relative to the commanded size). Issue 11's target:
an iteration on the paper's clock costs at most 1.5x one at 0.04 s, tracking within 3 %.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .common import machine, prepare_process

#: Camera steps per iteration as the controllers send them on the paper's clock: two NN-RL
#: actions (1 deg about x, then y) and an IBVS step [m, rad per iteration].
STEPS = (np.array([0, 0, 0, np.radians(1.0), 0, 0]),
         np.array([0, 0, 0, 0, -np.radians(1.0), 0]),
         np.array([0.01, -0.02, 0.03, np.radians(0.5), np.radians(-0.7), np.radians(1.0)]))
CLOCKS = {"paper (1 s, 20 x 50 ms)": (1.0, 20), "0.04 s, 20 x 2 ms (old default)": (0.04, 20),
          "real time (0.04 s, 40 x 1 ms)": (0.04, 40),
          "paper on 2 ms physics (1 s, 500 x 2 ms)": (1.0, 500)}


@dataclass
class ClockReport:
    name: str
    control_dt: float
    substeps: int
    step_ms: float  # median env.step without rendering
    step_render_ms: float  # median env.step with the 640 x 480 render
    tracking_translation: float  # worst relative error after the first iteration of a command
    tracking_rotation: float


def _relative_errors(env, steps, dt, repeats):
    """Worst relative error of the camera's displacement over one iteration against the
    commanded step, (translation, rotation)."""
    from vsrl.sim import poses

    worst = np.zeros(2)
    obs0 = env.reset().observation
    for step in steps:
        for k in range(repeats):
            obs1 = env.step(step / dt).observation
            # The first iteration of a new command carries the joint servos' lag (a few ms):
            # on the paper's clock it is within the target, at 0.04 s it is not; report both.
            if k or dt >= 1.0:
                moved = poses.displacement_twist(obs0["camera_pose"], obs1["camera_pose"])
                for i, part in enumerate((slice(0, 3), slice(3, 6))):
                    size = np.linalg.norm(step[part])
                    if size > 0:
                        worst[i] = max(worst[i], np.linalg.norm(moved[part] - step[part]) / size)
            obs0 = obs1
    return float(worst[0]), float(worst[1])


def _interleaved_step_ms(envs: list, dts: list, iterations: int, render: bool) -> list[float]:
    """Median env.step [ms] of each environment, timed in turn within every iteration so that
    a shared machine's changing load falls on all clocks alike."""
    for env in envs:
        env.task.render_images = render
        env.reset()
    times = [[] for _ in envs]
    for k in range(iterations):
        step = STEPS[k % len(STEPS)] * 0.2  # small steps: stay near the start pose
        for i, (env, dt) in enumerate(zip(envs, dts)):
            t0 = time.perf_counter()
            env.step(step / dt)
            times[i].append(time.perf_counter() - t0)
    return [1e3 * float(np.median(t)) for t in times]


def run_timebase_benchmark(iterations: int = 200) -> list[ClockReport]:
    prepare_process()
    from vsrl.sim.task import SceneConfig, make_environment

    envs, errors = [], []
    for dt, sub in CLOCKS.values():
        env = make_environment(SceneConfig(control_dt=dt, physics_substeps=sub))
        env.task.render_images = False
        errors.append(_relative_errors(env, STEPS, dt, repeats=3))
        envs.append(env)
    dts = [dt for dt, _ in CLOCKS.values()]
    bare = _interleaved_step_ms(envs, dts, iterations, render=False)
    rendered = _interleaved_step_ms(envs, dts, iterations, render=True)
    reports = [ClockReport(name, dt, sub, b, r, t_err, r_err)
               for (name, (dt, sub)), b, r, (t_err, r_err) in zip(CLOCKS.items(), bare, rendered, errors)]
    for env in envs:
        env.task.camera.close()
        env.physics.free()
    return reports


def format_reports(reports: list[ClockReport]) -> str:
    base = next(r for r in reports if r.control_dt < 1.0)  # 0.04 s on 20 sub-steps
    lines = ["time-base benchmark: one control iteration of the arm (env.step), medians",
             f"machine: {machine()}",
             f"{'clock':<42} {'step ms':>8} {'+render ms':>10} {'ratio':>6} {'ratio+render':>12} "
             f"{'track t':>8} {'track r':>8}"]
    for r in reports:
        lines.append(f"{r.name:<42} {r.step_ms:>8.3f} {r.step_render_ms:>10.3f} "
                     f"{r.step_ms / base.step_ms:>6.2f} {r.step_render_ms / base.step_render_ms:>12.2f} "
                     f"{100 * r.tracking_translation:>7.2f}% {100 * r.tracking_rotation:>7.2f}%")
    lines.append("ratio = cost / cost at 0.04 s in this run (target <= 1.5 on the paper's clock); "
                 "track = worst relative displacement error over one iteration (target <= 3 %; "
                 "at 0.04 s the first iteration of each new command is left out: servo lag)")
    return "\n".join(lines)
