"""Default rerun viewer layout for a servoing run, and the entity paths it refers to."""

from __future__ import annotations

import rerun.blueprint as rrb

# Entity tree mirrors the frames: the camera transform at world/camera, its pinhole and image
# below it, so 2D overlays (features, grid, areas) live in the image's pixel space.
WORLD = "world"
CAMERA = "world/camera"
IMAGE = "world/camera/image"
FEATURES = "world/camera/image/features"
DESIRED = "world/camera/image/desired"
GRID = "world/camera/image/grid"
AREAS = "world/camera/image/areas"
ARM = "world/arm"
TARGET = "world/target"
STATIC = "world/static"
ERROR_NORM = "metrics/error_norm"
TWIST_LINEAR = "metrics/twist/linear"
TWIST_ANGULAR = "metrics/twist/angular"
DELTA = "metrics/switching/delta"
STEP = "metrics/switching/step"
REWARD = "metrics/rl/reward"
Q_VALUES = "metrics/rl/q"


def default_blueprint() -> rrb.Blueprint:
    """3D scene and camera image on the left, time series (error, twist, switching, RL) on the right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="scene", origin=WORLD),
                rrb.Spatial2DView(name="camera image", origin=IMAGE),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="error norm [px]", origin=ERROR_NORM),
                rrb.TimeSeriesView(name="twist [m/s, rad/s]", origin="metrics/twist"),
                rrb.TimeSeriesView(name="delta / step", origin="metrics/switching"),
                rrb.TimeSeriesView(name="reward / Q", origin="metrics/rl"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )
