"""Changing light: the scene's lights and the target plate's brightness, set per episode or
changed in the middle of one (issue 15 point 4).

The scene (models/world.xml) has two directional lights and the headlight. A lighting state is
three numbers: an intensity factor on every light (directional diffuse, headlight ambient and
diffuse), a tilt of the directional lights' directions, and a factor on the target plate's
colour. :class:`Lighting` keeps the compiled values and writes a state into the model, so states
do not accumulate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vsrl.util import checks as _checks

#: The geom whose material is the target's plate (models/target_*.xml).
PLATE_GEOM = "target_plate"
#: The printed sheet of the AprilTag target (models/target_apriltag.xml): the plate factor
#: dims it with the plate (its black print with it, as paper under less light).
SHEET_GEOM = "tag_sheet"
#: Largest plate factor: the modelled plate (0.96 grey) brought to pure white.
PLATE_MAX = 1.04
#: Largest tilt of the lights [deg]: beyond it the key light grazes the target.
TILT_MAX_DEG = 80.0


@dataclass(frozen=True)
class LightingState:
    """Attributes:
        intensity: factor on every light's intensity (1 = the scene as modelled), > 0.
        tilt_deg: (about x, about y) rotation of the directional lights' directions [deg].
        plate: factor on the target plate's colour (1 = as modelled), in (0, 1.04].
    """

    intensity: float = 1.0
    tilt_deg: tuple[float, float] = (0.0, 0.0)
    plate: float = 1.0

    def __post_init__(self) -> None:
        _checks.positive("intensity", self.intensity)
        _checks.in_range("plate", self.plate, 0.0, PLATE_MAX)
        for a in self.tilt_deg:
            _checks.in_range("tilt_deg", a, -TILT_MAX_DEG, TILT_MAX_DEG, low_open=False)


@dataclass(frozen=True)
class LightingRandomization:
    """Per-episode draws of a :class:`LightingState`, uniform in each range, and an optional
    step change of the intensity at one iteration.

    Attributes:
        intensity: (low, high) of the intensity factor.
        tilt_deg: largest tilt of the lights about each axis [deg].
        plate: (low, high) of the plate's colour factor.
        step_iteration: iteration from which the intensity is multiplied by ``step_factor``
            (0: no step).
        step_factor: the step's factor, > 0.
        randomize: draw a state per episode (off: the scene's own light; the step applies
            either way).
    """

    intensity: tuple[float, float] = (0.3, 1.3)
    tilt_deg: float = 30.0
    plate: tuple[float, float] = (0.5, 1.0)
    step_iteration: int = 0
    step_factor: float = 0.5
    randomize: bool = False

    def __post_init__(self) -> None:
        _checks.boolean("randomize", self.randomize)
        for name, (lo, hi), top in (("intensity", self.intensity, math.inf), ("plate", self.plate, PLATE_MAX)):
            _checks.in_range(name, lo, 0.0, top)
            _checks.in_range(name, hi, lo, top, low_open=False)
        _checks.in_range("tilt_deg", self.tilt_deg, 0.0, TILT_MAX_DEG, low_open=False)
        _checks.integer("step_iteration", self.step_iteration, 0)
        _checks.positive("step_factor", self.step_factor)

    def draw(self, rng: np.random.Generator) -> LightingState:
        return LightingState(float(rng.uniform(*self.intensity)),
                             (float(rng.uniform(-self.tilt_deg, self.tilt_deg)),
                              float(rng.uniform(-self.tilt_deg, self.tilt_deg))),
                             float(rng.uniform(*self.plate)))


def _tilt(direction: np.ndarray, about_x_deg: float, about_y_deg: float) -> np.ndarray:
    ax, ay = math.radians(about_x_deg), math.radians(about_y_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(ax), -math.sin(ax)], [0, math.sin(ax), math.cos(ax)]])
    ry = np.array([[math.cos(ay), 0, math.sin(ay)], [0, 1, 0], [-math.sin(ay), 0, math.cos(ay)]])
    d = ry @ rx @ direction
    return d / np.linalg.norm(d)


class Lighting:
    """Writes :class:`LightingState` values into a physics' model (dm_control ``Physics``)."""

    def __init__(self, physics):
        m = physics.model
        self._model = m
        self._diffuse = np.array(m.light_diffuse, copy=True)
        self._dir = np.array(m.light_dir, copy=True)
        vis = m.vis.headlight
        self._head = (np.array(vis.ambient, copy=True), np.array(vis.diffuse, copy=True))
        plate = [g for g in range(m.ngeom) if m.geom(g).name == PLATE_GEOM]
        self._plate_mat = int(m.geom_matid[plate[0]]) if plate else -1
        self._plate_geom = plate[0] if plate else -1
        self._plate_rgba = (np.array(m.mat_rgba[self._plate_mat], copy=True) if self._plate_mat >= 0
                            else np.array(m.geom_rgba[self._plate_geom], copy=True) if plate else None)
        sheet = [g for g in range(m.ngeom) if m.geom(g).name == SHEET_GEOM]
        self._sheet_mat = int(m.geom_matid[sheet[0]]) if sheet else -1
        self._sheet_rgba = np.array(m.mat_rgba[self._sheet_mat], copy=True) if self._sheet_mat >= 0 else None
        self.state = LightingState()

    def apply(self, state: LightingState) -> None:
        m = self._model
        m.light_diffuse[:] = self._diffuse * state.intensity
        for i in range(m.nlight):
            m.light_dir[i] = _tilt(self._dir[i], *state.tilt_deg)
        m.vis.headlight.ambient[:] = self._head[0] * state.intensity
        m.vis.headlight.diffuse[:] = self._head[1] * state.intensity
        if self._plate_rgba is not None:
            rgba = self._plate_rgba.copy()
            rgba[:3] = np.clip(rgba[:3] * state.plate, 0.0, 1.0)
            if self._plate_mat >= 0:
                m.mat_rgba[self._plate_mat] = rgba
            else:
                m.geom_rgba[self._plate_geom] = rgba
        if self._sheet_rgba is not None:
            rgba = self._sheet_rgba.copy()
            rgba[:3] = np.clip(rgba[:3] * state.plate, 0.0, 1.0)
            m.mat_rgba[self._sheet_mat] = rgba
        self.state = state
