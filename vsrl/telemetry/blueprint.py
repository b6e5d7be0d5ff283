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
# The simulated scene's geometry: a transform per body at SCENE/<body>, its meshes below it
# (SCENE/<body>/<geom>); paths built by scene_body_path and scene_mesh_path.
SCENE = f"{WORLD}/scene"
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


def scene_body_path(body: str) -> str:
    """Entity path of a scene body (its transform): SCENE/<body>, the name escaped for rerun."""
    from rerun import escape_entity_path_part

    return f"{SCENE}/{escape_entity_path_part(body)}"


def scene_mesh_path(body: str, geom: str) -> str:
    """Entity path of one geom's mesh, below its body's transform."""
    from rerun import escape_entity_path_part

    return f"{scene_body_path(body)}/{escape_entity_path_part(geom)}"


def default_blueprint(eye=None) -> rrb.Blueprint:
    """3D scene and camera image on the left, time series (error, linear and angular twist,
    switching, RL) on the right. eye: optional (position (3,), look_target (3,)) [m] in the
    world frame, the 3D view's initial camera (default: rerun frames the whole scene)."""
    # Deferred: the recorder imports the paths above at module level, and a run without rerun
    # (mode "off") must not pay for importing rerun.
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="scene", origin=WORLD, **_eye_controls(rrb, eye)),
                rrb.Spatial2DView(name="camera image", origin=IMAGE),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="error norm [px]", origin=ERROR_NORM),
                # One unit per plot: m/s and rad/s on one axis hid the smaller of the two.
                rrb.TimeSeriesView(name="linear twist v [m/s]", origin=TWIST_LINEAR),
                rrb.TimeSeriesView(name="angular twist w [rad/s]", origin=TWIST_ANGULAR),
                rrb.TimeSeriesView(name="delta / step", origin=SWITCHING),
                rrb.TimeSeriesView(name="reward / Q", origin=RL),
            ),
            column_shares=[3, 2],
        ),
        # The iteration timeline, as the figures: one control iteration per step whatever the clock.
        rrb.TimePanel(timeline="iteration", state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


def _eye_controls(rrb, eye) -> dict:
    if eye is None:
        return {}
    position, target = eye
    return {"eye_controls": rrb.EyeControls3D(position=[float(x) for x in position],
                                              look_target=[float(x) for x in target],
                                              eye_up=[0.0, 0.0, 1.0])}
