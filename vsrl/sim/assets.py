"""Locating and compiling the MJCF scenes of models/.

The arms' meshes come from the installed example-robot-data package; their folder is resolved
at load time (the package ships data only, under `<site-packages>/cmeel.prefix/share/`), so no
install path is ever written in a model file. Which arms exist is `vsrl.sim.arms`.
"""

from __future__ import annotations

import sysconfig
from pathlib import Path

import mujoco

from vsrl.sim import arms
from vsrl.sim.arms import MODELS_DIR

#: The default robot's (UR5) and the free camera's scenes, by (plant, target). Other arms'
#: scenes: `scene_path(plant, target, robot)` or `arms.get_arm(robot).scenes`.
SCENES = {
    **{("arm", target): name for target, name in arms.get_arm(arms.DEFAULT_ARM).scenes.items()},
    ("free", "points"): "scene_free_points.xml",
    ("free", "blobs"): "scene_free_blobs.xml",
    ("free", "apriltag"): "scene_free_apriltag.xml",
}
ARM_FILE = arms.get_arm(arms.DEFAULT_ARM).arm_file


class AssetError(RuntimeError):
    """A model file or the example-robot-data meshes could not be found or compiled."""


def example_robot_data_dir() -> Path:
    """Folder `robots/` of the installed example-robot-data package."""
    candidates = []
    for key in ("purelib", "platlib", "data"):
        base = Path(sysconfig.get_paths()[key])
        candidates += [base / "cmeel.prefix/share/example-robot-data/robots",
                       base / "share/example-robot-data/robots"]
    for path in candidates:
        if (path / "ur_description").is_dir():
            return path
    raise AssetError(
        "example-robot-data is not installed (looked in: "
        + ", ".join(str(c) for c in candidates) + "); run `make install`"
    )


def scene_path(plant: str, target: str, robot: str = arms.DEFAULT_ARM) -> Path:
    """The built-in scene for a plant ("arm" or "free"), a target ("points", "blobs" or
    "apriltag") and,
    for the arm, a robot of `vsrl.sim.arms` (ignored by the free camera)."""
    try:
        if plant == "arm":
            return arms.get_arm(robot).scene_path(target)
        return MODELS_DIR / SCENES[(plant, target)]
    except (KeyError, arms.UnknownArmError) as err:
        raise AssetError(f"no scene for plant={plant!r}, target={target!r}, robot={robot!r} "
                         f"(known: {sorted(SCENES)}, robots {arms.known_arms()}): {err}") from None


def _resolve_mesh(file: str) -> str:
    """Absolute path of an arm mesh written as `<mesh_prefix>...` in its MJCF; other files are
    left as they are (MuJoCo resolves them against the model's folder)."""
    for arm in arms.ARMS.values():
        if arm.mesh_prefix in file:
            # Includes prefix the including file's folder; keep only the part after the prefix.
            rel = file[file.index(arm.mesh_prefix) + len(arm.mesh_prefix):]
            return str(example_robot_data_dir() / arm.mesh_dir / rel)
    return file


def load_spec(path: Path) -> mujoco.MjSpec:
    """Parse an MJCF file and point its arm meshes at the installed example-robot-data."""
    path = Path(path)
    if not path.is_file():
        raise AssetError(f"model file not found: {path}")
    spec = mujoco.MjSpec.from_file(str(path))
    for mesh in spec.meshes:
        mesh.file = _resolve_mesh(mesh.file)
    return spec


def compile_scene(plant: str, target: str, *, width: int | None = None,
                  height: int | None = None, fovy_deg: float | None = None,
                  intrinsics_px: tuple[float, float, float, float] | None = None,
                  occluder: str | None = None,
                  path: Path | None = None, robot: str = arms.DEFAULT_ARM,
                  tag: tuple[str, int] | None = None) -> mujoco.MjModel:
    """Compile a scene (the built-in one for plant/target/robot, or `path`); optionally set the
    wrist camera's resolution (pixels) and either its vertical field of view (degrees) or its
    intrinsics ``(fx, fy, cx, cy)`` [px] (which need the resolution); ``occluder``: add the
    occluder of that shape (``vsrl.sim.occluder``), parked; ``tag``: (family, id) of the tag
    printed into the scene's texture ``tag_print`` (``vsrl.vision.tag``; the AprilTag target),
    generated here so that no image file is needed."""
    path = Path(path) if path else scene_path(plant, target, robot)
    spec = load_spec(path)
    cam = spec.camera("wrist_camera")
    if cam is None:
        raise AssetError(f"{path} has no camera named 'wrist_camera'")
    if width is not None and height is not None:
        cam.resolution = [int(width), int(height)]
    if fovy_deg is not None:
        cam.fovy = float(fovy_deg)
    if intrinsics_px is not None:
        if width is None or height is None:
            raise ValueError("intrinsics_px needs the image width and height")
        # MuJoCo's intrinsic camera: with the sensor size in pixels, focal lengths are in pixels
        # and the principal point is the offset of the image centre ((W-1)/2, (H-1)/2 in the
        # pixel-centre convention) from it, negated on both axes (measured: rendered centroids
        # within 0.1 px of the projection with fx != fy and an off-centre principal point).
        fx, fy, cx, cy = map(float, intrinsics_px)
        cam.sensor_size = [int(width), int(height)]
        cam.focal_length = [fx, fy]
        cam.principal_length = [-(cx - (width - 1) / 2.0), -(cy - (height - 1) / 2.0)]
    if occluder is not None:
        from vsrl.sim import occluder as _occluder

        _occluder.add_to_spec(spec, occluder)
    if tag is not None:
        from vsrl.vision import tag as _tag

        if not _tag.print_into(spec, *tag):
            raise AssetError(f"{path} has no texture named {_tag.TEXTURE_NAME!r} to print the tag into")
    try:
        return spec.compile()
    except ValueError as err:
        raise AssetError(f"cannot compile {path}: {err}") from err


def flattened_xml(path: Path) -> str:
    """One MJCF file, includes inlined and mesh paths absolute: what MuJoCo compiles, in a form
    Pinocchio's MJCF parser reads."""
    spec = load_spec(path)
    try:
        return spec.to_xml()
    except ValueError as err:
        raise AssetError(f"cannot compile {path}: {err}") from err
