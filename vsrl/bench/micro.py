"""Micro benchmarks of the per-iteration helpers whose speed tests used to assert on: the rerun
recorder's `log_iteration` (640 x 480 RGB, JPEG q75, writer thread as in a run; with the arm as
a skeleton polyline, and with the UR5 scene's meshes and a pose per moving body), one
`Trajectory.append`, `detect_blobs` on a 640 x 480 RGB image of four discs, and the lens:
one distortion remap of a 640 x 480 frame (RGB and grey; issue 15 target <= 1 ms).

Inputs are synthetic and fixed (no simulation loop, no torch; the scene's meshes come from the
compiled UR5 MJCF), so the figures compare across commits.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .common import machine, prepare_process
from .timing import time_calls

W, H = 640, 480
_SHIFT = 4  # cv2 fixed-point bits: sub-pixel disc centres, so the blobs move smoothly


@dataclass
class MicroReport:
    """Recorder figures per frame [ms] and size [MB per 1000 frames]; append [us]; blobs [ms]."""

    frames: int
    recorder_call_ms: float
    recorder_frame_ms: float
    recorder_mb_per_1000: float
    appends: int
    append_us: float
    blob_repeats: int
    blobs_median_ms: float
    blobs_found: int
    lens_rgb_ms: float = float("nan")
    lens_grey_ms: float = float("nan")
    #: The same three recorder figures with the scene (static meshes, 7 body poses per frame)
    #: instead of the skeleton polyline.
    scene_call_ms: float = float("nan")
    scene_frame_ms: float = float("nan")
    scene_mb_per_1000: float = float("nan")

    def format(self) -> str:
        rows = [("recorder log_iteration, caller's time", f"{self.recorder_call_ms:8.3f} ms per frame"),
                ("recorder, first call until close returns", f"{self.recorder_frame_ms:8.3f} ms per frame"),
                ("recorder file size", f"{self.recorder_mb_per_1000:8.2f} MB per 1000 frames"),
                ("  with the scene: caller's time", f"{self.scene_call_ms:8.3f} ms per frame"),
                ("  with the scene: until close returns", f"{self.scene_frame_ms:8.3f} ms per frame"),
                ("  with the scene: file size", f"{self.scene_mb_per_1000:8.2f} MB per 1000 frames"),
                ("Trajectory.append", f"{self.append_us:8.2f} us per row"),
                (f"detect_blobs 640x480 RGB, {self.blobs_found} blobs, median",
                 f"{self.blobs_median_ms:8.3f} ms"),
                ("lens distortion remap 640x480 RGB, median", f"{self.lens_rgb_ms:8.3f} ms"),
                ("lens distortion remap 640x480 grey, median", f"{self.lens_grey_ms:8.3f} ms")]
        return "\n".join([
            f"micro benchmark: {self.frames} recorder frames, {self.appends} appends, "
            f"{self.blob_repeats} blob detections",
            f"machine: {machine()}",
            *(f"{label:<42}{value}" for label, value in rows),
        ])


def discs_image(centres: np.ndarray, radius_px: float = 12.0) -> np.ndarray:
    """(H, W, 3) uint8: black anti-aliased discs at `centres` (N, 2) [px] on white."""
    img = np.full((H, W, 3), 255, np.uint8)
    for u, v in centres:
        cv2.circle(img, (round(u * 2**_SHIFT), round(v * 2**_SHIFT)), round(radius_px * 2**_SHIFT),
                   (0, 0, 0), -1, cv2.LINE_AA, _SHIFT)
    return img


def _square(k: int, n: int) -> np.ndarray:
    """(4, 2) [px]: a square of points shrinking and turning towards the image centre."""
    s = 1.0 - k / max(n - 1, 1)
    c, si = np.cos(0.6 * s), np.sin(0.6 * s)
    rel = np.array([[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]]) * (1.0 + 0.5 * s)
    return np.array([320.0, 240.0]) + s * np.array([120.0, 80.0]) + rel @ np.array([[c, si], [-si, c]])


def _ur5_scene(frames: int):
    """The UR5 points scene's geometry (``log_setup``'s ``scene``) and per-frame body poses
    along a fixed joint sweep from the home keyframe (MuJoCo kinematics only)."""
    import mujoco

    from vsrl.sim import assets
    from vsrl.sim.scene_geometry import scene_geometry

    model = assets.compile_scene("arm", "points")
    data = mujoco.MjData(model)
    geometry = scene_geometry(model)
    home = model.key_qpos[0].copy()
    mujoco.mj_kinematics(model, data)
    setup = geometry.as_arrays(data)
    poses = []
    for k in range(frames):
        data.qpos[:] = home + 0.3 * k / max(frames - 1, 1)
        mujoco.mj_kinematics(model, data)
        poses.append(geometry.body_poses(data))
    return setup, poses


def time_recorder(frames: int, out_dir: Path, scene: bool = False) -> tuple[float, float, float]:
    """(caller ms per frame, ms per frame up to the end of close, MB per 1000 frames) of a saved
    recording with the run's defaults (JPEG q75, background writer, every argument logged).
    scene: log the UR5 scene (meshes once, body poses every frame) instead of the skeleton
    polyline of joint origins, as a run does."""
    from vsrl.telemetry import RerunRecorder

    images = [discs_image(_square(k, frames)) for k in range(frames)]
    setup, poses = _ur5_scene(frames) if scene else (None, None)
    path = out_dir / ("micro_scene.rrd" if scene else "micro.rrd")
    rec = RerunRecorder("save", path, jpeg_quality=75)
    start = time.perf_counter()
    rec.log_setup(image_size=(W, H), fu=800.0, fv=800.0, u0=320.0, v0=240.0, grid_cell_px=20,
                  areas_px=[("area 1", (260.0, 180.0, 280.0, 200.0))], desired_uv=_square(frames, frames),
                  target_points_w=np.zeros((4, 3)), scene=setup)
    wMc = np.eye(4)
    links = None if scene else np.linspace([0.0, 0.0, 0.0], [0.6, 0.3, 0.4], 7)
    for k in range(frames):
        uv = _square(k, frames)
        rec.log_iteration(iteration=k + 1, t=float(k), image=images[k], uv=uv, visible=np.ones(4, bool),
                          wMc=wMc, link_positions_w=links, body_poses_w=poses[k] if scene else None,
                          twist=np.full(6, 0.01), error_norm=100.0 - k,
                          delta=k % 2, step=1, reward=30.0, q_values=[0.1, 0.2, 0.3, 0.4])
    rec.close()
    total = time.perf_counter() - start
    if not rec.complete:
        raise RuntimeError(f"recorder benchmark: {rec.failures} failed writes")
    return (1e3 * rec.seconds_logging / frames, 1e3 * total / frames,
            path.stat().st_size / frames * 1000 / 1e6)


def time_trajectory(rows: int) -> float:
    """Mean time [us] of one `Trajectory.append` of a 4-point, 6-joint row over `rows` appends
    (the buffers grow by doubling on the way, as in a long episode)."""
    from vsrl.telemetry import Trajectory

    traj = Trajectory(4, 6)
    data = [dict(iteration=k + 1, t=float(k), camera_xyz_o=np.array([0.1 * k, 0.0, 1.0]),
                 camera_rpy_deg_o=np.zeros(3), twist=np.full(6, 1e-3 * k), q=np.full(6, 0.1 * k),
                 qd=np.zeros(6), uv=_square(k % 100, 100), visible=np.ones(4, bool),
                 error_norm=100.0 / (k + 1), step=1, delta=k % 2, state=np.array([0.5, 0.5]),
                 action=k % 4, reward=30.0, controller="nnrl") for k in range(rows)]
    start = time.perf_counter()
    for row in data:
        traj.append(**row)
    return 1e6 * (time.perf_counter() - start) / rows


def time_blobs(repeats: int) -> tuple[float, int]:
    """(median ms, blobs found) of `detect_blobs` on a 640 x 480 RGB image of four discs."""
    from vsrl.vision import detect_blobs

    img = discs_image(_square(0, 2))
    found = len(detect_blobs(img)[0])  # also the warm-up call
    return 1e3 * float(np.median(time_calls(lambda: detect_blobs(img), repeats))), found


def time_lens(repeats: int) -> tuple[float, float]:
    """(RGB, grey) median ms of one `DistortionMaps.apply` at 640 x 480 (a barrel lens)."""
    from vsrl.vision.camera import Intrinsics
    from vsrl.vision.lens import Distortion, DistortionMaps

    maps = DistortionMaps(Intrinsics.from_fovy(45.0, W, H), Distortion(-0.12, 0.03, 0.001, -0.0008, 0.0))
    rgb = discs_image(_square(0, 2))
    grey = np.ascontiguousarray(rgb[:, :, 0])
    out = []
    for img in (rgb, grey):
        maps.apply(img)
        out.append(1e3 * float(np.median(time_calls(lambda img=img: maps.apply(img), repeats))))
    return out[0], out[1]


def run_micro_benchmark(frames: int = 100, appends: int = 2000, blob_repeats: int = 200,
                        out_dir: Path | None = None) -> MicroReport:
    """All three figures; the recording goes to `out_dir` (default: a temporary folder)."""
    prepare_process()  # the same process set-up as the other benchmarks (one torch thread)
    with tempfile.TemporaryDirectory(prefix="vsrl-micro-") as tmp:
        # Alternated, the lower of two runs each: the two recorder variants share the machine's noise.
        runs = [time_recorder(frames, Path(out_dir or tmp), scene) for scene in (False, True, False, True)]
    (call_ms, frame_ms, mb), scene_fig = (tuple(map(min, zip(*runs[0::2]))), tuple(map(min, zip(*runs[1::2]))))
    blobs_ms, found = time_blobs(blob_repeats)
    lens_rgb, lens_grey = time_lens(blob_repeats)
    return MicroReport(frames, call_ms, frame_ms, mb, appends, time_trajectory(appends),
                       blob_repeats, blobs_ms, found, lens_rgb, lens_grey, *scene_fig)
