"""Locating and compiling the MJCF scenes of models/.

The UR5 meshes come from the installed example-robot-data package; their folder is resolved at
load time (the package ships data only, under `<site-packages>/cmeel.prefix/share/`), so no
install path is ever written in a model file.
"""

from __future__ import annotations

import sysconfig
from pathlib import Path

import mujoco

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"

SCENES = {
    ("arm", "points"): "scene_arm_points.xml",
    ("arm", "blobs"): "scene_arm_blobs.xml",
    ("free", "points"): "scene_free_points.xml",
    ("free", "blobs"): "scene_free_blobs.xml",
}
ARM_FILE = "ur5_arm.xml"
_MESH_ANCHOR = "ur5/"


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


def ur5_mesh_dir() -> Path:
    return example_robot_data_dir() / "ur_description" / "meshes"


def ur5_urdf_path() -> Path:
    return example_robot_data_dir() / "ur_description" / "urdf" / "ur5_robot.urdf"


def scene_path(plant: str, target: str) -> Path:
    try:
        name = SCENES[(plant, target)]
    except KeyError:
        raise AssetError(f"no scene for plant={plant!r}, target={target!r}; "
                         f"known: {sorted(SCENES)}") from None
    return MODELS_DIR / name


def load_spec(path: Path) -> mujoco.MjSpec:
    """Parse an MJCF file and point its UR5 meshes at the installed example-robot-data."""
    path = Path(path)
    if not path.is_file():
        raise AssetError(f"model file not found: {path}")
    spec = mujoco.MjSpec.from_file(str(path))
    meshes = list(spec.meshes)
    if meshes:
        mesh_dir = ur5_mesh_dir()
        for mesh in meshes:
            # Includes prefix the including file's folder; keep only the package-relative part.
            rel = mesh.file[mesh.file.index(_MESH_ANCHOR):] if _MESH_ANCHOR in mesh.file else mesh.file
            mesh.file = str(mesh_dir / rel)
    return spec


def compile_scene(plant: str, target: str, *, width: int | None = None,
                  height: int | None = None, fovy_deg: float | None = None,
                  path: Path | None = None) -> mujoco.MjModel:
    """Compile a scene (the built-in one for plant/target, or `path`); optionally set the
    wrist camera's resolution (pixels) and vertical field of view (degrees)."""
    path = Path(path) if path else scene_path(plant, target)
    spec = load_spec(path)
    cam = spec.camera("wrist_camera")
    if cam is None:
        raise AssetError(f"{path} has no camera named 'wrist_camera'")
    if width is not None and height is not None:
        cam.resolution = [int(width), int(height)]
    if fovy_deg is not None:
        cam.fovy = float(fovy_deg)
    try:
        return spec.compile()
    except ValueError as err:
        raise AssetError(f"cannot compile {path}: {err}") from err


def flattened_arm_xml() -> str:
    """The arm MJCF with absolute mesh paths (for Pinocchio's MJCF parser)."""
    return load_spec(MODELS_DIR / ARM_FILE).to_xml()
