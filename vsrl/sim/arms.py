"""Which arms exist and where their files are: one `ArmSpec` per built-in robot.

An arm is the MJCF of the arm alone in models/ (`arm_file`), its meshes from the installed
example-robot-data package, and one scene per target that includes the world, the arm and the
target. Every scene follows the same conventions (models/README.md): an `optical_frame` site
(x right, y down, z forward), a MuJoCo camera `wrist_camera`, a `home` keyframe with the camera
at the desired pose of Tables 1-2, one velocity actuator per joint and no other joints, so
`qpos` is exactly the arm's joint vector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"


class UnknownArmError(ValueError):
    """No built-in arm of that name."""


@dataclass(frozen=True)
class ArmSpec:
    """One built-in arm.

    Mesh paths in `arm_file` start with `mesh_prefix` (e.g. "ur5/collision/base.stl"); at load
    time that prefix is replaced by the folder `<example-robot-data>/robots/<mesh_dir>/`, so no
    install path is ever written in a model file.
    """

    name: str
    arm_file: str  # file in models/: the arm alone (wrist camera, optical frame, keyframe)
    package: str  # example-robot-data folder under robots/ the arm comes from
    mesh_dir: str  # folder under robots/ that `mesh_prefix` stands for
    mesh_prefix: str  # how the arm's mesh paths start in its MJCF
    scenes: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))  # target -> file
    home_key: str = "home"  # keyframe whose camera sits at the desired pose of Tables 1-2
    max_joint_speed: float = math.pi  # rad/s, the lowest joint speed limit of the arm
    dof: int = 6

    @property
    def arm_path(self) -> Path:
        return MODELS_DIR / self.arm_file

    def scene_path(self, target: str) -> Path:
        """The built-in scene of this arm looking at `target` ("points", "blobs", "apriltag")."""
        try:
            return MODELS_DIR / self.scenes[target]
        except KeyError:
            raise UnknownArmError(f"arm {self.name!r} has no scene for target {target!r}; "
                                  f"known targets: {sorted(self.scenes)}") from None


ARMS: MappingProxyType = MappingProxyType({
    "ur5": ArmSpec(
        name="ur5", arm_file="ur5_arm.xml", package="ur_description",
        mesh_dir="ur_description/meshes/ur5", mesh_prefix="ur5/",
        scenes=MappingProxyType({"points": "scene_arm_points.xml",
                                 "blobs": "scene_arm_blobs.xml",
                                 "apriltag": "scene_arm_apriltag.xml"}),
        # The UR5's joints allow 180 deg/s; the mapping's default speed limit is the same pi.
        max_joint_speed=math.pi, dof=6),
    "panda": ArmSpec(
        name="panda", arm_file="panda_arm.xml", package="panda_description",
        mesh_dir="panda_description/meshes", mesh_prefix="panda/",
        scenes=MappingProxyType({"points": "scene_panda_points.xml",
                                 "blobs": "scene_panda_blobs.xml",
                                 "apriltag": "scene_panda_apriltag.xml"}),
        # Franka's limits: 2.175 rad/s on joints 1-4, 2.61 on 5-7 (the URDF); one uniform
        # limit, the lowest, keeps the speed rule a single scale of the whole qdot.
        max_joint_speed=2.175, dof=7),
})
DEFAULT_ARM = "ur5"


def get_arm(name: str) -> ArmSpec:
    """The built-in arm `name`; UnknownArmError (a ValueError) lists the known ones."""
    try:
        return ARMS[name]
    except (KeyError, TypeError):
        raise UnknownArmError(f"unknown robot {name!r}; known robots: {sorted(ARMS)}") from None


def known_arms() -> list[str]:
    return sorted(ARMS)
