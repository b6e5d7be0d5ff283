"""Default rerun viewer layout for a servoing run, and the entity paths (the one place each is
spelled: the recorder logs to these constants)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import rerun.blueprint as rrb

# Entity tree mirrors the frames: the camera transform at world/camera, its pinhole and image
# below it, so 2D overlays (features, grid, areas) live in the image's pixel space.
WORLD = "world"
CAMERA = f"{WORLD}/camera"
IMAGE = f"{CAMERA}/image"
FEATURES = f"{IMAGE}/features"
DESIRED = f"{IMAGE}/desired"
GRID = f"{IMAGE}/grid"
AREAS = f"{IMAGE}/areas"
ARM = f"{WORLD}/arm"
TARGET = f"{WORLD}/target"
# Time series, grouped as the blueprint's views show them.
METRICS = "metrics"
ERROR_NORM = f"{METRICS}/error_norm"
TWIST = f"{METRICS}/twist"
TWIST_LINEAR = f"{TWIST}/linear"
TWIST_ANGULAR = f"{TWIST}/angular"
SWITCHING = f"{METRICS}/switching"
DELTA = f"{SWITCHING}/delta"
STEP = f"{SWITCHING}/step"
RL = f"{METRICS}/rl"
REWARD = f"{RL}/reward"
Q_VALUES = f"{RL}/q"


def default_blueprint() -> rrb.Blueprint:
    """3D scene and camera image on the left, time series (error, twist, switching, RL) on the right."""
    # Deferred: the recorder imports the paths above at module level, and a run without rerun
    # (mode "off") must not pay for importing rerun.
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="scene", origin=WORLD),
                rrb.Spatial2DView(name="camera image", origin=IMAGE),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="error norm [px]", origin=ERROR_NORM),
                rrb.TimeSeriesView(name="twist [m/s, rad/s]", origin=TWIST),
                rrb.TimeSeriesView(name="delta / step", origin=SWITCHING),
                rrb.TimeSeriesView(name="reward / Q", origin=RL),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )
