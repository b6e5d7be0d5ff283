"""Episode recorders: a no-op base and a rerun (.rrd file or live viewer) implementation.

The control loop calls `log_setup` once, `log_iteration` every iteration and `close` at the end.
A recorder must never break the loop: `RerunRecorder` catches every failing rerun call, counts
it, and reports `complete = False` after `close()` instead of raising.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from pathlib import Path

import cv2
import numpy as np

from . import blueprint as paths
from .areas import normalize_areas
from .scalar_columns import ScalarColumns

_log = logging.getLogger(__name__)

MODES = ("off", "save", "spawn")
#: Batcher tick [s] of a saved recording (see RerunRecorder.__init__).
_FILE_FLUSH_TICK_S = 5.0

# Distinct colours for feature points P1..P4 (and more), RGB.
_POINT_COLORS = np.array(
    [[230, 25, 75], [60, 180, 75], [0, 130, 200], [245, 130, 48], [145, 30, 180], [70, 240, 240]],
    dtype=np.uint8,
)


class Recorder:
    """No-op recorder; also the interface. Accepts and ignores everything."""

    complete: bool = True
    failures: int = 0

    def log_setup(self, **kwargs) -> None:
        """Static scene data, once; see `RerunRecorder.log_setup` for the arguments."""

    def log_iteration(self, **kwargs) -> None:
        """Per-iteration data; see `RerunRecorder.log_iteration` for the arguments."""

    def close(self) -> None:
        """Flush and release resources. Idempotent."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_recorder(mode: str, path: str | Path | None = None, **kwargs) -> Recorder:
    """"off" -> no-op `Recorder`; "save" (needs `path`, an .rrd file) or "spawn" -> `RerunRecorder`."""
    if mode not in MODES:
        raise ValueError(f"recorder mode must be one of {MODES}, got {mode!r}")
    if mode == "off":
        return Recorder()
    return RerunRecorder(mode, path, **kwargs)


class RerunRecorder(Recorder):
    """Logs an episode to rerun 0.41, into an .rrd file ("save") or a spawned viewer ("spawn").

    Timelines: `iteration` (sequence, 1-based) and `sim_time` (duration, seconds).
    Entity paths are listed in `vsrl.telemetry.blueprint`.
    jpeg_quality: JPEG quality of the camera image (None logs raw pixels, ~7x larger);
    image_every: log the image every n-th call only (the rest of the data is logged every call);
    scalar_flush_every: time series and the scene's body poses are buffered and sent in columns
    every n calls (and at close), so a live viewer's plots and arm lag by up to n iterations
    (one ``rr.log`` per body and iteration costs ~0.12 ms on the writer, ~8x a column's share).
    background: convert, compress and send on a writer thread (in call order, at most
    `queue_size` iterations behind; `close` waits for all of it), so JPEG encoding overlaps the
    next physics step and render instead of adding to the loop; False writes in the caller.
    Attributes after use: `complete` (False if any write failed), `failures` (count),
    `frames` (log_iteration calls), `seconds_logging` (caller's wall time inside log_iteration).
    """

    def __init__(
        self,
        mode: str,
        path: str | Path | None = None,
        *,
        app_id: str = "vsrl",
        jpeg_quality: int | None = 75,
        image_every: int = 1,
        scalar_flush_every: int = 25,
        recording_id: str | None = None,
        background: bool = True,
        queue_size: int = 16,
    ):
        import rerun as rr  # deferred: importing rerun costs ~0.35 s, the "off" path should not pay it

        if mode not in ("save", "spawn"):
            raise ValueError(f"RerunRecorder mode must be 'save' or 'spawn', got {mode!r}")
        if mode == "save" and path is None:
            raise ValueError("RerunRecorder(mode='save') needs a path")
        self._rr = rr
        self.mode = mode
        self.path = Path(path) if path is not None else None
        self.jpeg_quality = jpeg_quality
        self.image_every = max(1, int(image_every))
        self.scalar_flush_every = max(1, int(scalar_flush_every))
        self._scalars = ScalarColumns()
        # The scene of log_setup(scene=...): entity paths of the moving bodies, their buffered
        # poses (iteration, t, positions (M, 3), quaternions xyzw (M, 4)), and the body count.
        self._moving_paths: list[str] = []
        self._moving_index = np.zeros(0, dtype=np.int64)
        self._scene_bodies = 0
        self._poses: list = []
        self.complete = True
        self.failures = 0
        self.frames = 0
        self.seconds_logging = 0.0
        self._closed = False
        self._series_named: set[str] = set()
        # A private stream, not the global one: several recorders (e.g. parallel runs in tests)
        # must not write into each other's files.
        # A file is read after the run: its chunks are cut by size (2 MiB) and a 5 s tick, not
        # rerun's 200 ms tick, whose ~2 KB of metadata per chunk and entity made the file grow
        # with the run's wall time (4.6 MB per 1000 iterations at 16 s, 8.1 MB at 145 s on a
        # loaded machine; docs/rerun.md). A live viewer keeps the default tick.
        batcher = rr.ChunkBatcherConfig(flush_tick=_FILE_FLUSH_TICK_S) if mode == "save" else None
        self._rec = rr.RecordingStream(app_id, recording_id=recording_id or str(uuid.uuid4()),
                                       batcher_config=batcher)
        blueprint = paths.default_blueprint()
        if mode == "save":
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._call(self._rec.save, self.path)
        else:
            self._call(self._rec.spawn, default_blueprint=blueprint)
        self._call(self._rec.send_blueprint, blueprint)
        # All per-iteration rerun calls happen on one thread: rerun's set_time is thread-local.
        self._jobs: queue.Queue | None = None
        self._writer: threading.Thread | None = None
        if background:
            self._jobs = queue.Queue(maxsize=max(1, int(queue_size)))
            self._writer = threading.Thread(target=self._write_jobs, name="vsrl-rerun", daemon=True)
            self._writer.start()

    # ----- writer thread ------------------------------------------------------------------------

    def _submit(self, fn, *args) -> None:
        if self._jobs is None:
            self._call(fn, *args)
        else:
            self._jobs.put((fn, args))  # blocks when the writer is queue_size jobs behind

    def _write_jobs(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            fn, args = job
            self._call(fn, *args)

    # ----- failure containment -----------------------------------------------------------------

    def _call(self, fn, *args, **kwargs) -> None:
        try:
            fn(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - telemetry must not stop the control loop
            self.failures += 1
            self.complete = False
            if self.failures <= 3:
                _log.warning("rerun write failed (%d so far): %r", self.failures, exc)

    def _log(self, entity: str, make_archetype, *, static: bool = False) -> None:
        """Build the archetype inside the guard too: bad input raises while converting."""

        def write():
            # Strict (thread-local, so other rerun users are unaffected): archetype constructors and
            # Image.compress otherwise only warn on bad data, and we want to count it as a failure.
            with self._rr.error_utils.catch_and_log_exceptions(context=entity, strict=True):
                self._rec.log(entity, make_archetype(), static=static, strict=True)

        self._call(write)

    # ----- static scene --------------------------------------------------------------------------

    def log_setup(
        self,
        *,
        image_size: tuple[int, int],
        fu: float,
        fv: float,
        u0: float,
        v0: float,
        grid_cell_px: float | None = None,
        areas_px=None,
        desired_uv=None,
        target_points_w=None,
        image_plane_distance_m: float = 0.1,
        scene=None,
    ) -> None:
        """Log the data that does not change during the episode, as static.

        image_size (w, h) [px]; fu, fv, u0, v0 [px] true intrinsics of the rendering camera;
        grid_cell_px [px] RL grid cell (drawn as lines on the image); areas_px labelled rectangles
        (see `areas.normalize_areas`); desired_uv (N, 2) [px]; target_points_w (N, 3) [m] in the
        world frame; image_plane_distance_m [m] depth at which the viewer draws the image plane.
        scene: the simulated scene's geometry, a dict of plain arrays: ``bodies`` (B,) names,
        ``moving`` (B,) bool, ``positions`` (B, 3) [m] and ``quaternions_wxyz`` (B, 4) of the
        bodies in the world now, and ``meshes``: dicts with ``name``, ``body`` (index into
        ``bodies``), ``vertices`` (V, 3) [m] and ``normals`` (V, 3) in the body frame, ``faces``
        (F, 3) vertex indices, ``rgba`` (4,) in [0, 1]. The meshes and the fixed bodies' poses
        are logged once, as static; the moving bodies' poses are the ``body_poses_w`` of every
        `log_iteration`.
        """
        self._submit(self._log_setup, image_size, fu, fv, u0, v0, grid_cell_px, areas_px, desired_uv,
                     target_points_w, image_plane_distance_m)
        if scene is not None:
            self._submit(self._log_scene, scene)

    def _log_setup(self, image_size, fu, fv, u0, v0, grid_cell_px, areas_px, desired_uv, target_points_w,
                   image_plane_distance_m) -> None:
        rr = self._rr
        w, h = image_size
        self._log(paths.WORLD, lambda: rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)  # MuJoCo world
        self._log(
            paths.IMAGE,
            lambda: rr.Pinhole(
                focal_length=[float(fu), float(fv)],
                principal_point=[float(u0), float(v0)],
                resolution=[int(w), int(h)],
                camera_xyz=rr.ViewCoordinates.RDF,  # optical frame: x right, y down, z forward
                image_plane_distance=image_plane_distance_m,
            ),
            static=True,
        )
        if grid_cell_px:
            self._log(paths.GRID, lambda: rr.LineStrips2D(
                _grid_lines(w, h, grid_cell_px), colors=[[160, 160, 160, 90]], radii=0.5, draw_order=5.0),
                static=True)
        areas = normalize_areas(areas_px)
        if areas:
            self._log(paths.AREAS, lambda: rr.Boxes2D(
                mins=[[a.u_min, a.v_min] for a in areas],
                sizes=[[a.width, a.height] for a in areas],
                labels=[a.label for a in areas],
                colors=[[0, 160, 0], [230, 120, 0], [120, 0, 200], [120, 80, 40]][: len(areas)],
                draw_order=6.0,
            ), static=True)
        if desired_uv is not None:
            d = np.asarray(desired_uv, dtype=np.float32).reshape(-1, 2)
            self._log(paths.DESIRED, lambda: rr.Points2D(
                d, colors=_POINT_COLORS[np.arange(len(d)) % len(_POINT_COLORS)], radii=6.0,
                labels=[f"P{i + 1}*" for i in range(len(d))], draw_order=8.0), static=True)
        if target_points_w is not None:
            p = np.asarray(target_points_w, dtype=np.float32).reshape(-1, 3)
            self._log(paths.TARGET, lambda: rr.Points3D(
                p, colors=_POINT_COLORS[np.arange(len(p)) % len(_POINT_COLORS)], radii=0.01,
                labels=[f"P{i + 1}" for i in range(len(p))]), static=True)
        self._name_series(paths.TWIST_LINEAR, ["vx [m/s]", "vy [m/s]", "vz [m/s]"])
        self._name_series(paths.TWIST_ANGULAR, ["wx [rad/s]", "wy [rad/s]", "wz [rad/s]"])

    def _log_scene(self, scene) -> None:
        """Static meshes under one transform per body; the fixed bodies' transforms static too."""
        rr = self._rr
        names = [str(b) or f"body_{i}" for i, b in enumerate(scene["bodies"])]
        moving = np.asarray(scene["moving"], dtype=bool).reshape(len(names))
        positions = np.asarray(scene["positions"], dtype=np.float64).reshape(len(names), 3)
        quats = np.asarray(scene["quaternions_wxyz"], dtype=np.float64).reshape(len(names), 4)
        paths_ = [paths.scene_body_path(n) for n in names]
        for i in np.flatnonzero(~moving):
            # Not for a moving body: in rerun a static component shadows every temporal one.
            self._log(paths_[i], lambda i=i: rr.Transform3D(
                translation=positions[i], quaternion=rr.Quaternion(xyzw=quats[i, [1, 2, 3, 0]])), static=True)
        world_points = []
        for mesh in scene["meshes"]:
            body = int(mesh["body"])
            self._log(paths.scene_mesh_path(names[body], str(mesh["name"])), lambda mesh=mesh: _mesh3d(rr, mesh),
                      static=True)
            if names[body] != "world":  # MuJoCo's body 0: the floor, table, pedestal
                v = np.asarray(mesh["vertices"], dtype=np.float64).reshape(-1, 3)
                world_points.append(v @ _quat_matrix(quats[body]).T + positions[body])
        self._moving_paths = [p for p, m in zip(paths_, moving) if m]
        self._moving_index = np.flatnonzero(moving)
        self._scene_bodies = len(names)
        if world_points:
            # A view that frames the robot and the target, not the whole floor.
            self._call(self._rec.send_blueprint, paths.default_blueprint(eye=_eye(np.concatenate(world_points))))

    def _name_series(self, entity: str, names: list[str]) -> None:
        rr = self._rr
        self._log(entity, lambda: rr.SeriesLines(names=names), static=True)
        self._series_named.add(entity)

    # ----- per iteration -------------------------------------------------------------------------

    def log_iteration(
        self,
        *,
        iteration: int,
        t: float,
        image=None,
        uv=None,
        visible=None,
        wMc=None,
        link_positions_w=None,
        body_poses_w=None,
        twist=None,
        error_norm: float | None = None,
        delta: int | None = None,
        step: int | None = None,
        reward: float | None = None,
        q_values=None,
    ) -> None:
        """Log one control iteration at (iteration, t [s]); every argument but the time is optional.

        image (H, W, 3) or (H, W) uint8, JPEG-compressed unless jpeg_quality is None; uv (N, 2) [px]
        with NaN rows for invisible points and visible (N,) bool (only visible points are drawn);
        wMc (4, 4) camera optical frame in world [m]; link_positions_w (K, 3) [m] joint origins
        base-to-tool drawn as one polyline (a skeleton, for callers without a scene);
        body_poses_w (positions (B, 3) [m], quaternions (B, 4) w x y z) of the bodies of
        log_setup's ``scene`` in its order (only the moving ones are logged); twist (6,)
        [m/s, rad/s]; error_norm [px]; delta, step ints; reward (NaN/None skipped); q_values (A,)
        Q-value per action.
        """
        start = time.perf_counter()
        if self._jobs is not None:
            # The writer reads the arrays later: copy them (the camera reuses its pixel buffer).
            image, uv, visible, wMc, link_positions_w, twist, q_values = (
                _copied(a) for a in (image, uv, visible, wMc, link_positions_w, twist, q_values))
            body_poses_w = _copied_pair(body_poses_w)
        self._submit(self._iteration_job, iteration, t, image, uv, visible, wMc, link_positions_w,
                     body_poses_w, twist, error_norm, delta, step, reward, q_values)
        self.seconds_logging += time.perf_counter() - start

    def _iteration_job(self, *args) -> None:
        # Our own conversions (np.asarray, reshape) can raise on bad input too: guard the lot.
        self._call(self._log_iteration, *args)
        self.frames += 1
        if self.frames % self.scalar_flush_every == 0:
            self._flush_scalars()
            self._flush_poses()

    def _log_iteration(self, iteration, t, image, uv, visible, wMc, link_positions_w, body_poses_w,
                       twist, error_norm, delta, step, reward, q_values) -> None:
        rr, rec = self._rr, self._rec
        self._call(rec.set_time, "iteration", sequence=int(iteration))
        self._call(rec.set_time, "sim_time", duration=float(t))
        if wMc is not None:
            m = np.asarray(wMc, dtype=np.float64)
            self._log(paths.CAMERA, lambda: rr.Transform3D(translation=m[:3, 3], mat3x3=m[:3, :3]))
        if image is not None and self.frames % self.image_every == 0:
            self._log(paths.IMAGE, lambda: self._image(image))
        if uv is not None:
            self._log(paths.FEATURES, lambda: _features(uv, visible, rr))
        if link_positions_w is not None:
            links = np.asarray(link_positions_w, dtype=np.float32)
            self._log(paths.ARM, lambda: rr.LineStrips3D([links], colors=[[110, 110, 110]], radii=0.02))
        series = self._scalars
        if error_norm is not None:
            series.add(paths.ERROR_NORM, iteration, t, error_norm)
        if twist is not None:
            tw = np.asarray(twist, dtype=np.float64).reshape(6)
            series.add(paths.TWIST_LINEAR, iteration, t, tw[:3])
            series.add(paths.TWIST_ANGULAR, iteration, t, tw[3:])
        if delta is not None:
            series.add(paths.DELTA, iteration, t, delta)
        if step is not None:
            series.add(paths.STEP, iteration, t, step)
        if reward is not None and np.isfinite(reward):
            series.add(paths.REWARD, iteration, t, reward)
        if q_values is not None:
            q = np.asarray(q_values, dtype=np.float64).reshape(-1)
            if paths.Q_VALUES not in self._series_named:
                self._name_series(paths.Q_VALUES, [f"Q(a{k})" for k in range(len(q))])
            series.add(paths.Q_VALUES, iteration, t, q)
        if body_poses_w is not None and self._moving_paths:  # last: bad poses lose nothing else
            positions, quats = body_poses_w
            b = self._scene_bodies
            positions = np.asarray(positions, dtype=np.float64).reshape(b, 3)[self._moving_index]
            quats = np.asarray(quats, dtype=np.float64).reshape(b, 4)[self._moving_index]
            self._poses.append((int(iteration), float(t), positions, quats[:, [1, 2, 3, 0]]))

    def _flush_scalars(self) -> None:
        rr = self._rr
        for entity, its, ts, vals in self._scalars.drain():

            def send(entity=entity, its=its, ts=ts, vals=vals):
                values = np.array(vals, dtype=np.float64)  # (T, k); raises on ragged rows
                self._rec.send_columns(
                    entity,
                    indexes=[rr.TimeColumn("iteration", sequence=np.array(its, dtype=np.int64)),
                             rr.TimeColumn("sim_time", duration=np.array(ts, dtype=np.float64))],
                    columns=rr.Scalars.columns(scalars=values.reshape(-1)).partition(
                        [values.shape[1]] * len(its)),
                    strict=True,
                )

            self._call(send)

    def _flush_poses(self) -> None:
        """The buffered poses of the moving bodies: one Transform3D column per body."""
        rows, self._poses = self._poses, []
        if rows:
            self._call(self._send_poses, rows)

    def _send_poses(self, rows) -> None:
        rr = self._rr
        its = np.array([r[0] for r in rows], dtype=np.int64)
        ts = np.array([r[1] for r in rows], dtype=np.float64)
        positions = np.stack([r[2] for r in rows])  # (T, M, 3)
        quats = np.stack([r[3] for r in rows])  # (T, M, 4) x y z w
        indexes = [rr.TimeColumn("iteration", sequence=its), rr.TimeColumn("sim_time", duration=ts)]
        for j, path in enumerate(self._moving_paths):

            def send(path=path, j=j):
                self._rec.send_columns(
                    path, indexes=indexes,
                    columns=rr.Transform3D.columns(translation=positions[:, j], quaternion=quats[:, j]),
                    strict=True)

            self._call(send)

    def _image(self, image):
        img = np.asarray(image)
        if self.jpeg_quality is None:
            return self._rr.Image(img)
        # OpenCV's libjpeg-turbo encodes a 640 x 480 frame in ~0.6 ms against ~1.3 ms for
        # rr.Image.compress, and releases the interpreter lock while it does, which the loop's
        # own Python work on the other core needs.
        if img.ndim == 3 and img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(self.jpeg_quality)])
        if not ok:
            raise ValueError(f"JPEG encoding failed for an image of shape {np.shape(image)}")
        return self._rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg")

    # ----- end -----------------------------------------------------------------------------------

    def close(self) -> None:
        """Flush everything to the sink and close it; then check that a saved file exists."""
        if self._closed:
            return
        self._closed = True
        if self._writer is not None:
            self._jobs.put(None)
            self._writer.join()
        self._flush_scalars()
        self._flush_poses()
        self._call(self._rec.flush, timeout_sec=30.0)
        self._call(self._rec.disconnect)
        if self.mode == "save" and not (self.path.is_file() and self.path.stat().st_size > 0):
            self.failures += 1
            self.complete = False


def _copied(value):
    """A copy of an array-like for the writer thread; bad input is passed on as it is, to be
    counted as a failed write there like any other."""
    if value is None:
        return None
    try:
        return np.array(value)
    except Exception:  # noqa: BLE001 - e.g. ragged lists
        return value


def _mesh3d(rr, mesh):
    """One geom's mesh (a dict of log_setup's ``scene``) as a Mesh3D in its body's frame."""
    rgba = np.round(255.0 * np.clip(np.asarray(mesh["rgba"], dtype=np.float64).reshape(4), 0.0, 1.0))
    normals = mesh.get("normals")
    return rr.Mesh3D(
        vertex_positions=np.asarray(mesh["vertices"], dtype=np.float32).reshape(-1, 3),
        triangle_indices=np.asarray(mesh["faces"], dtype=np.uint32).reshape(-1, 3),
        vertex_normals=None if normals is None else np.asarray(normals, dtype=np.float32).reshape(-1, 3),
        albedo_factor=rgba.astype(np.uint8))


def _quat_matrix(q_wxyz) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(c) for c in q_wxyz)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


#: Direction [world, z up] from which the 3D view first looks at the scene: from the side of
#: the arm's -y, in front of it and above, so the arm's profile and the target are both seen.
_EYE_DIRECTION = np.array([0.55, -1.0, 0.6]) / np.linalg.norm([0.55, -1.0, 0.6])


def _eye(points_w: np.ndarray):
    """(eye position, look target) [m] that frame points (N, 3) [m]: the target their box's
    centre, the eye along _EYE_DIRECTION one box diagonal away (the arm fills the view)."""
    lo, hi = points_w.min(axis=0), points_w.max(axis=0)
    centre = 0.5 * (lo + hi)
    distance = max(float(np.linalg.norm(hi - lo)), 0.1)
    return centre + distance * _EYE_DIRECTION, centre


def _copied_pair(value):
    """`_copied` of a (positions, quaternions) pair; anything else is passed on as it is."""
    if value is None:
        return None
    try:
        positions, quats = value
    except Exception:  # noqa: BLE001 - counted as a failed write on the writer
        return value
    return _copied(positions), _copied(quats)


def _grid_lines(w: int, h: int, cell: float) -> list[np.ndarray]:
    """Vertical and horizontal lines every `cell` px across a w x h image, as 2-point strips."""
    us = np.arange(0.0, w + 0.5 * cell, cell)
    vs = np.arange(0.0, h + 0.5 * cell, cell)
    vertical = [np.array([[u, 0.0], [u, h]], dtype=np.float32) for u in us]
    horizontal = [np.array([[0.0, v], [w, v]], dtype=np.float32) for v in vs]
    return vertical + horizontal


def _features(uv, visible, rr):
    uv = np.asarray(uv, dtype=np.float32).reshape(-1, 2)
    keep = np.all(np.isfinite(uv), axis=1)
    if visible is not None:
        keep &= np.asarray(visible, dtype=bool).reshape(-1)
    idx = np.flatnonzero(keep)
    # keypoint_ids keep a feature's identity when some points drop out of view
    return rr.Points2D(uv[idx], keypoint_ids=idx, colors=_POINT_COLORS[idx % len(_POINT_COLORS)],
                       radii=4.0, draw_order=9.0)
