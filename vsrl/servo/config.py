"""Task configs: the TOML files in tasks/ validated into the settings dataclasses that use them.

Each setting is declared once, in the dataclass that uses it: its default, its type and its
range check (``__post_init__``, raising ``vsrl.util.checks.SettingError``). A ``[section]`` of
a task file is validated by pydantic straight into that dataclass (``[scene]`` into
``vsrl.sim.task.SceneSettings``, ``[ibvs]`` into ``vsrl.control.ibvs.IBVSConfig``, ``[features]``
into ``vsrl.vision.pipeline.FeatureSettings``, ``[depth]`` into ``vsrl.vision.depth.DepthSettings``,
``[disturbances]`` into ``vsrl.vision.disturbances.DisturbanceSettings``, ``[camera]`` into
``vsrl.vision.lens.CameraFileSettings``, ``[lighting]``, ``[occluder]``, ``[rl.network]``,
``[rl.database]``), or, for a section that holds the settings of
several classes, into a small model here whose dataclass-typed fields listed in ``FLAT`` take
their keys flat from the section's table (``[rl]``: ActionSet, AgentConfig, NNRLConfig,
RehearsalConfig; ``[controller]``: HybridConfig). The keys of a dataclass are its field names,
unless the field's metadata says otherwise:

* ``{"key": "max_angular_deg"}``: the key's name in task files; ``{"key": None}``: no key (the
  task sets it from elsewhere, e.g. IBVSConfig.dt is scene.control_dt);
* ``{"unit": "deg"}``: the key is in degrees, the field in radians (``"unit_if": (key, value)``:
  only when that sibling key has that value, as rl.magnitude for angular actions).

The IBVS gain, for example: ``[ibvs] lam`` in a task file -> :func:`validate` (pydantic builds
``IBVSConfig`` from the table; its ``__post_init__`` checks the range, ``dt`` is scene.control_dt)
-> ``vsrl.servo.builders.ibvs`` (``IBVS(cfg.ibvs, ...)``) -> ``vsrl.control.ibvs.IBVS.compute``
(``config.gain(|e|)``, Eq 5).

The settings only the servo uses (task, start (with its optional distribution, whose
``[start.box]`` / ``[start.shell]`` tables validate into ``vsrl.sim.start_distribution``'s
StartBox / StartShell), desired, run, and the servo's own keys of
controller and rl) are declared here. Unknown keys, wrong
types, NaN/infinity and out-of-range numbers raise ConfigError naming the file, the key path
and the value (a mistyped key, section or choice with the closest known one; an error caused
by an override, or by a check across keys that it takes part in, names that override: see
:func:`blame`). `controller.kind` must name an entry of vsrl.servo.registry. Angles are in
degrees, lengths in metres, image quantities in pixels. Only `run.py` reads files; this module
parses text and dicts.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import math
import re
import tomllib
import types
import typing
from typing import Annotated, Any, ClassVar, Literal, Union

import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from vsrl.control.actions import ActionSet
from vsrl.control.agents import AgentConfig
from vsrl.control.database import DatabaseConfig
from vsrl.control.hybrid import HybridConfig
from vsrl.control.ibvs import IBVSConfig
from vsrl.control.nnrl import NNRLConfig
from vsrl.control.qnet import QNetConfig
from vsrl.control.rehearsal import RehearsalConfig
from vsrl.servo import registry as controllers
from vsrl.servo.errors import MISSING, ConfigError  # noqa: F401 - ConfigError is part of this module's API
from vsrl.sim.lighting import LightingRandomization
from vsrl.sim.occluder import OccluderConfig
from vsrl.sim.start_distribution import StartBox, StartShell
from vsrl.sim.task import SceneConfig, SceneSettings
from vsrl.util.checks import SettingError
from vsrl.vision.depth import DepthSettings
from vsrl.vision.disturbances import DisturbanceSettings
from vsrl.vision.lens import CameraFileSettings
from vsrl.vision.pipeline import FeatureSettings

Finite = Annotated[float, Field(allow_inf_nan=False)]
PositiveInt = Annotated[int, Field(gt=0)]
Vec3 = tuple[Finite, Finite, Finite]




class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)
    #: Dataclass-typed fields whose keys sit flat in this section's table.
    FLAT: ClassVar[tuple[str, ...]] = ()


class TaskSection(Section):
    name: str = "task"
    paper_section: str = ""
    description: str = ""


class PoseSection(Section):
    """Camera pose in the paper's world frame o: position [m], roll/pitch/yaw [deg]."""

    position: Vec3
    rpy_deg: Vec3


class StartSection(PoseSection):
    """The start pose (``position`` [m], ``rpy_deg`` [deg], frame o) and, optionally, a
    distribution around it that ``ServoEnv.reset(seed)`` draws each episode's start from
    (``vsrl.sim.start_distribution``; docs/starts.md):

    * ``distribution``: "none" (the pose itself, every episode: the default), "box"
      (``[start.box]``: ``StartBox``, uniform offsets around the pose) or "shell"
      (``[start.shell]``: ``StartShell``, CNS-style around the target; the pose is then
      only the start of runs with the distribution off);
    * ``margin_px``: a drawn start must see every target point in front of the camera and
      inside the image shrunk by this many pixels, else it is drawn again;
    * ``min_visible``: how many target points a drawn start must see so (default: all of
      them; Table 2's starts see only 1-4 on purpose);
    * ``max_attempts``: draws per reset before giving up (an unreachable start of the arm
      counts as one too).

    The table of the chosen shape may be left out (its defaults: +-5 cm and +-5 deg for the
    box); the other shape's table is an error. With distribution "none" both tables are
    ignored and dropped from the resolved config, so ``--set start.distribution="none"``
    switches a task's distribution off.
    """

    distribution: Literal["none", "box", "shell"] = "none"
    margin_px: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.0
    max_attempts: PositiveInt = 100
    min_visible: PositiveInt | None = None  # None: every target point
    box: StartBox | None = None
    shell: StartShell | None = None

    @model_validator(mode="after")
    def _one_shape(self) -> "StartSection":
        kind = self.distribution
        for other in ("box", "shell"):
            if kind != "none" and other != kind and getattr(self, other) is not None:
                raise SettingError(other, getattr(self, other),
                                   f"is given but start.distribution is {kind!r} (remove the "
                                   f"[start.{other}] table or choose distribution {other!r})")
        # The model is frozen; these run once, while it is being built.
        if kind == "none":
            object.__setattr__(self, "box", None)
            object.__setattr__(self, "shell", None)
        elif getattr(self, kind) is None:
            object.__setattr__(self, kind, StartBox() if kind == "box" else StartShell())
        return self

    @property
    def shape(self) -> StartBox | StartShell | None:
        """The distribution's dataclass, or None for distribution "none"."""
        return None if self.distribution == "none" else getattr(self, self.distribution)


class RLSection(Section):
    """The NN-RL step of the hybrid: the servo's keys (algorithm, grid, areas) and, flat in the
    same table, the keys of ActionSet (actions, magnitude: deg/s for angular actions, paper 1;
    m/s for linear ones, paper 0.01), AgentConfig (alpha, gamma, epsilon), NNRLConfig (hold,
    max_hold, tracked_index, background_training, ...) and RehearsalConfig (rehearsal_episodes,
    rehearsal_max_steps: the warm start on the grid world; 0 episodes = from scratch)."""

    FLAT: ClassVar[tuple[str, ...]] = ("action_set", "agent", "nnrl", "rehearsal")

    algorithm: Literal["q_learning", "sarsa"] = "q_learning"
    cell_px: PositiveInt = 20
    area1_cells: tuple[PositiveInt, PositiveInt] = (9, 7)
    area2_cells: tuple[PositiveInt, PositiveInt] = (5, 5)
    action_set: ActionSet = ActionSet(magnitude=(math.radians(1.0),) * 2)
    agent: AgentConfig = AgentConfig()
    nnrl: NNRLConfig = NNRLConfig()
    rehearsal: RehearsalConfig = RehearsalConfig()
    database: DatabaseConfig = DatabaseConfig()
    network: QNetConfig = QNetConfig()

    @property
    def tracked_index(self) -> int:
        return self.nnrl.tracked_index

    @property
    def actions(self) -> str:
        """The action kind (the task key rl.actions)."""
        return self.action_set.kind

    @property
    def magnitude(self) -> tuple[float, float]:
        """The action magnitudes as the task key rl.magnitude gives them (deg/s or m/s)."""
        return _to_toml(ActionSet, self.action_set)["magnitude"]


class ControllerSection(Section):
    """The servo's episode limits and, flat in the same table, HybridConfig's keys
    (tolerance_px: stop when the error norm is under it, ...)."""

    FLAT: ClassVar[tuple[str, ...]] = ("hybrid",)

    # One of vsrl.servo.registry.KINDS (checked below, so a registered kind is a valid one).
    kind: str = "hybrid"
    max_iterations: PositiveInt = 2000
    # Iterations with no feature before "target_lost", and with no command from the controller
    # (e.g. IBVS on fewer than three points) before "no_command".
    lost_target_iterations: PositiveInt = 50
    # After this many stale measurements in a row (dropped frames) the camera is stopped until a
    # fresh one arrives, as a servo interface halts on a stale command; with no fresh one for
    # lost_target_iterations the episode ends "stale_measurements".
    stale_iterations: PositiveInt = 3
    # A trained policy (vsrl.train) for kind "policy": its JSON description, relative to the
    # task file's folder or the repository.
    policy: str = ""
    hybrid: HybridConfig = HybridConfig()

    @property
    def tolerance_px(self) -> float:
        return self.hybrid.tolerance_px


class RunSection(Section):
    seed: Annotated[int, Field(ge=0)] = 0
    rerun: Literal["off", "save", "spawn"] = "save"
    jpeg_quality: Annotated[int, Field(ge=1, le=100)] = 75  # images in the recording
    image_every: PositiveInt = 1  # log the camera image every n-th iteration (cheaper logging)
    figures: bool = True


_START = SceneConfig()


class TaskConfig(Section):
    task: TaskSection = TaskSection()
    scene: SceneSettings = SceneSettings()
    start: StartSection = StartSection(position=_START.start_xyz_o, rpy_deg=_START.start_rpy_deg)
    desired: PoseSection = PoseSection(position=(0.8, -0.6, 0.0), rpy_deg=(0.0, 0.0, 0.0))
    camera: CameraFileSettings = CameraFileSettings()
    lighting: LightingRandomization = LightingRandomization()
    occluder: OccluderConfig = OccluderConfig()
    features: FeatureSettings = FeatureSettings()
    depth: DepthSettings = DepthSettings()
    disturbances: DisturbanceSettings = DisturbanceSettings()
    controller: ControllerSection = ControllerSection()
    # IBVS's control period is the scene's (scene.control_dt), set by validate().
    ibvs: IBVSConfig = IBVSConfig()
    rl: RLSection = RLSection()
    run: RunSection = RunSection()

    def cross_check(self) -> None:
        """Checks across sections (after each setting passed its own): ConfigError on the
        key the message is about, with ``related`` the other keys whose values take part
        (:func:`validate` names the one the user set). The RL areas are checked only for a
        controller that uses them (``registry.ControllerKind.two_step``: the hybrid); the grid
        of every run, as the Eq 18 reward in trajectory.csv is computed on it."""
        scene, rl, ctl, lost = self.scene, self.rl, self.controller, self.controller.lost_target_iterations
        cols, rows = scene.width // rl.cell_px, scene.height // rl.cell_px
        image = f"the {scene.width} x {scene.height} px image (scene.width x scene.height)"
        if cols < 2 or rows < 2:
            raise ConfigError(f"leaves a grid of {cols} x {rows} cells on {image}; the RL grid "
                              "(Eq 18's reward, logged by every run) needs at least 2 x 2",
                              key="rl.cell_px", value=rl.cell_px, related=("scene.width", "scene.height"))
        if controllers.get(ctl.kind).two_step:
            for key in ("area1_cells", "area2_cells"):
                w, h = getattr(rl, key)
                if w > cols or h > rows:
                    raise ConfigError(f"is larger than the {cols} x {rows} grid of rl.cell_px = "
                                      f"{rl.cell_px} px cells on {image}", key=f"rl.{key}",
                                      value=[w, h], related=("scene.width", "scene.height", "rl.cell_px"))
        if self.features.latency_iterations >= lost:
            raise ConfigError(f"is not below controller.lost_target_iterations = {lost}: the "
                              "controller would act on measurements older than the budget after "
                              "which a target counts as lost", key="features.latency_iterations",
                              value=self.features.latency_iterations,
                              related=("controller.lost_target_iterations",))
        if ctl.stale_iterations > lost:
            raise ConfigError(f"must not exceed controller.lost_target_iterations = {lost}",
                              key="controller.stale_iterations", value=ctl.stale_iterations,
                              related=("controller.lost_target_iterations",))
        if rl.tracked_index > 3:
            raise ConfigError("must index one of the target's 4 points (0-3)", key="rl.tracked_index",
                              value=rl.tracked_index)


# -- the task file's keys of the dataclasses ---------------------------------------------------

def _unwrap(tp) -> Any:
    """The class inside ``X | None`` (or X itself)."""
    if typing.get_origin(tp) in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else tp
    return tp


def _field_types(cls) -> dict[str, Any]:
    """Field name -> type (Optional unwrapped) of a Section or a dataclass."""
    if isinstance(cls, type) and issubclass(cls, BaseModel):
        return {n: _unwrap(f.annotation) for n, f in cls.model_fields.items()}
    hints = typing.get_type_hints(cls)
    return {f.name: _unwrap(hints[f.name]) for f in dataclasses.fields(cls) if f.init}


def _is_dataclass_type(tp) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _keys(cls) -> dict[str, tuple[str, dataclasses.Field | None]]:
    """Task-file key -> (field name, dataclass field or None) of a Section or a dataclass; the
    keys of a Section's FLAT parts are its own."""
    if isinstance(cls, type) and issubclass(cls, BaseModel):
        out = {n: (n, None) for n in cls.model_fields if n not in cls.FLAT}
        for part in cls.FLAT:
            for key in _keys(_field_types(cls)[part]):
                if key in out:
                    raise TypeError(f"{cls.__name__}: key {key!r} of {part} is declared twice")
                out[key] = (part, None)
        return out
    return {f.metadata.get("key", f.name): (f.name, f) for f in dataclasses.fields(cls)
            if f.init and f.metadata.get("key", f.name) is not None}


def _in_degrees(cls, f: dataclasses.Field | None, sibling) -> bool:
    """The key of field ``f`` of dataclass ``cls`` is in degrees; ``sibling(name)`` gives the
    value of another field (for "unit_if")."""
    if f is None or f.metadata.get("unit") != "deg":
        return False
    cond = f.metadata.get("unit_if")
    return cond is None or sibling(cond[0]) == cond[1]


def _scale(value, fn):
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)):
        return fn(value)
    if isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                for v in value):
        return [fn(v) for v in value]
    return value  # a wrong type: the schema reports it


def _from_toml(cls, table: Any, path: tuple, source: str) -> Any:
    """A task file's table -> the input of ``cls`` (field names, SI units); unknown keys raise.
    ``table`` has every key (the defaults merged in), so "unit_if" can read its sibling."""
    if not isinstance(table, dict) or not _is_settings(cls):
        return table
    keys, types_ = _keys(cls), _field_types(cls)
    out: dict = {}
    for key, value in table.items():
        if key not in keys:
            raise _unknown(path, key, value, keys, source)
        name, f = keys[key]
        owner, into = cls, out
        if f is None and name != key:  # a FLAT part's key
            owner, into = types_[name], out.setdefault(name, {})
            name, f = _keys(owner)[key]
        if _in_degrees(owner, f, lambda n, owner=owner: table.get(_key_of(owner, n))):
            value = _scale(value, math.radians)
        into[name] = _from_toml(_field_types(owner)[name], value, path + (key,), source)
    return out


def _unknown(path: tuple, key: str, value: Any, known, source: str) -> ConfigError:
    """The error of a key (a section, at the top) that the schema does not have, with the
    closest known name."""
    what = "unknown section" if not path else "unknown table" if isinstance(value, dict) else "unknown key"
    return ConfigError(what + _did_you_mean(path, key, known), source, ".".join((*path, key)),
                       MISSING if isinstance(value, dict) else value)


def _did_you_mean(path: tuple, key: str, known) -> str:
    """"; did you mean scene.width?" for a mistyped ``key`` under ``path``: the closest of the
    ``known`` keys there, else the same key in another section (scene.tolerance_px ->
    controller.tolerance_px); "" if nothing is close (the known sections, at the top)."""
    close = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
    if close:
        return f"; did you mean {'.'.join((*path, close[0]))}?"
    elsewhere = [k for k in _all_keys() if k.rsplit(".", 1)[-1] == key]
    if elsewhere:
        return f"; did you mean {' or '.join(elsewhere[:3])}?"
    return f"; the sections are {', '.join(known)}" if not path else ""


def _key_type(cls, key: str) -> Any:
    """The type behind task-file key ``key`` of a Section or a dataclass (a FLAT part's key
    resolved to its dataclass's field)."""
    name, f = _keys(cls)[key]
    types_ = _field_types(cls)
    if f is None and name != key:  # a FLAT part's key
        part = types_[name]
        return _field_types(part)[_keys(part)[key][0]]
    return types_[name]


def _keys_at(path) -> list[str]:
    """The task-file keys of the table at ``path`` (a list of keys), [] if it is no table."""
    cls: Any = TaskConfig
    for key in path:
        if not _is_settings(cls) or key not in _keys(cls):
            return []
        cls = _key_type(cls, key)
    return list(_keys(cls)) if _is_settings(cls) else []


def check_keys(keys, source: str = "<config>", origin: str = "") -> None:
    """ConfigError (with a did-you-mean) for the first dotted key of ``keys`` that no task
    file may set, e.g. a sweep axis's "scene.widht"; the values are not looked at."""
    for dotted in keys:
        path = [k for k in str(dotted).split(".") if k]
        for i, key in enumerate(path):
            known = _keys_at(path[:i])
            if key not in known:
                err = _unknown(tuple(path[:i]), key, MISSING, known, source)
                raise ConfigError(err.message, source, err.key, MISSING, origin)
            if not _keys_at(path[: i + 1]):
                break  # a value (its own keys, e.g. of a start.box table, are the schema's)


@functools.cache
def _all_keys(cls: Any = None, prefix: tuple = ()) -> tuple[str, ...]:
    """Every dotted key of the schema (tables included), for did-you-mean across sections."""
    cls = TaskConfig if cls is None else cls
    out: list[str] = []
    for key in _keys(cls):
        tp, dotted = _key_type(cls, key), ".".join((*prefix, key))
        out.append(dotted)
        if _is_settings(tp):
            out += _all_keys(tp, (*prefix, key))
    return tuple(out)


def _key_of(cls, name: str) -> str:
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    return f.metadata.get("key", f.name) or f.name


def _is_settings(cls) -> bool:
    return _is_dataclass_type(cls) or (isinstance(cls, type) and issubclass(cls, BaseModel))


def _to_toml(cls, obj: Any) -> Any:
    """A Section or settings dataclass -> its task-file table (keys, task-file units)."""
    if not _is_settings(type(obj)):
        return [_to_toml(None, v) for v in obj] if isinstance(obj, (tuple, list)) else obj
    types_ = _field_types(type(obj))
    out: dict = {}
    for key, (name, f) in _keys(type(obj)).items():
        holder = obj
        if f is None and name != key:  # a FLAT part's key
            holder = getattr(obj, name)
            name, f = _keys(types_[name])[key]
        value = getattr(holder, name)
        if value is None:
            continue
        if _in_degrees(type(holder), f, lambda n, holder=holder: getattr(holder, n)):
            # Rounded so a default in rad is the degrees it was written in (30.0, not 29.999...).
            value = _scale(value, lambda r: round(math.degrees(r), 10))
        out[key] = _to_toml(None, value)
    return out


def _toml_path(loc: tuple) -> list:
    """A validation error's location (field names) -> the task file's key path."""
    cls: Any = TaskConfig
    out: list = []
    for part in loc:
        if isinstance(part, int):
            out.append(part)
            continue
        if not isinstance(part, str) or not _is_settings(cls):
            continue
        types_ = _field_types(cls)
        if part not in types_:
            continue  # a union branch's name, a validator's tag
        if isinstance(cls, type) and issubclass(cls, BaseModel) and part in cls.FLAT:
            cls = types_[part]
            continue
        key = part
        if _is_dataclass_type(cls):
            f = {f.name: f for f in dataclasses.fields(cls)}[part]
            key = f.metadata.get("key", f.name) or f.name
        out.append(key)
        cls = types_[part]
    return out


DEFAULTS: dict = _to_toml(TaskConfig, TaskConfig())


def _lookup(raw: dict, loc) -> Any:
    node: Any = raw
    for part in loc:
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, (list, tuple)) and isinstance(part, int) and part < len(node):
            node = node[part]
        else:
            return None
    return node


def _error(err: dict, raw: dict, source: str) -> ConfigError:
    """The first validation error, under its task-file key."""
    loc = tuple(p for p in err["loc"] if not str(p).startswith("function-"))
    cause = (err.get("ctx") or {}).get("error")
    if isinstance(cause, SettingError):
        # A dataclass's own check: its field name (dotted for nested settings, an index
        # stripped: the whole value is reported) under the dataclass's location.
        names = tuple(re.sub(r"\[\d+\]$", "", p) for p in cause.name.split("."))
        path = _toml_path(loc + names)
        value = _lookup(raw, path)
        return ConfigError(cause.requirement, source, ".".join(map(str, path)),
                           cause.value if value is None else value)
    path = _toml_path(loc)
    key = ".".join(map(str, path))
    kind = err["type"]
    if kind in ("extra_forbidden", "unexpected_keyword_argument") and path:
        return _unknown(tuple(map(str, path[:-1])), str(path[-1]), err.get("input"),
                        _keys_at(path[:-1]), source)
    if kind in ("extra_forbidden", "unexpected_keyword_argument"):
        return ConfigError("unknown key", source, key, err.get("input"))
    if kind == "missing" and path and isinstance(path[-1], int):
        return ConfigError(f"expected {_expected_length(path[:-1])} values", source,
                           ".".join(map(str, path[:-1])), _lookup(raw, path[:-1]))
    if kind == "too_long":
        return ConfigError(f"expected {_expected_length(path)} values", source, key, _lookup(raw, path))
    if kind in ("missing", "missing_argument"):
        return ConfigError("missing key", source, key, MISSING)
    msg = err["msg"].removeprefix("Value error, ")
    if kind == "literal_error" and isinstance(err.get("input"), str):
        allowed = re.findall(r"'([^']*)'", str((err.get("ctx") or {}).get("expected", "")))
        close = difflib.get_close_matches(err["input"], allowed, n=1, cutoff=0.5)
        msg += f"; did you mean {close[0]!r}?" if close else ""
    if not key:  # cross-field checks carry their key in the message
        return ConfigError(msg, source)
    value = _lookup(raw, path)
    return ConfigError(msg, source, key, err.get("input") if value is None else value)


def validate(raw: dict, source: str = "<config>", overridden: dict[str, str] | None = None) -> TaskConfig:
    """Validate a raw dict (parsed TOML) into a TaskConfig; raise ConfigError on the first
    problem, naming its key path and value.

    ``overridden``: dotted key -> where its value came from (e.g. "from --set"), for the keys
    set on top of the file (:func:`load_text`); an error on such a key, or on a check across
    keys that one of them takes part in, names that key and its origin (:func:`blame`)."""
    try:
        return _validate(raw, source)
    except ConfigError as err:
        raise blame(err, overridden or {}, raw) from None


def _validate(raw: dict, source: str) -> TaskConfig:
    merged = _merge(DEFAULTS, raw)  # a partial section keeps the defaults of the rest
    data = _from_toml(TaskConfig, merged, (), source)
    if isinstance(data.get("ibvs"), dict) and isinstance(data.get("scene"), dict):
        data["ibvs"]["dt"] = data["scene"].get("control_dt")  # IBVS runs on the scene's clock
    try:
        # Through JSON: strict validation takes tables as dataclasses and arrays as tuples there.
        cfg = TaskConfig.model_validate_json(json.dumps(data))
    except ValidationError as exc:
        raise _error(exc.errors()[0], merged, source) from None
    if cfg.controller.kind not in controllers.KINDS:
        close = difflib.get_close_matches(cfg.controller.kind, controllers.names(), n=1, cutoff=0.5)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ConfigError(f"unknown controller kind; {hint}known: {', '.join(controllers.names())}",
                          source, "controller.kind", cfg.controller.kind)
    if not cfg.camera.calibration_file:
        try:
            cfg.camera.build(cfg.scene)
        except SettingError as err:
            key = f"camera.{err.name}" if err.name in _keys(CameraFileSettings) else "camera.distortion"
            raise ConfigError(err.requirement, source, key, _lookup(merged, key.split("."))) from None
    try:
        cfg.cross_check()
    except ConfigError as err:
        raise ConfigError(err.message, source, err.key, err.value, related=err.related) from None
    return cfg


def _touches(key: str, path: str) -> bool:
    """Setting ``path`` sets ``key``, or part of it (a table and the keys in it)."""
    return key == path or key.startswith(path + ".") or path.startswith(key + ".")


def blame(err: ConfigError, overridden: dict[str, str], raw: dict | None = None,
          config: TaskConfig | None = None) -> ConfigError:
    """``err`` pointed at the key the user changed: of its key and its ``related`` keys (a
    check across keys), the first one set by an override (``overridden``: dotted key ->
    origin, e.g. "from --set"), else the first one the file sets (``raw``: the parsed file
    with the overrides), else its own; an error on a whole table (``desired``) names the key
    of it that was overridden. Pointed at another key, the message says what that value made
    of the checked one: "scene.width = 100 (from --set): then rl.area1_cells = [9, 7] is
    larger than ...". Values come from ``config`` if given, else from ``raw`` and the
    defaults. Used by :func:`validate`, and by the commands for errors found while building
    a task (with ``config``)."""
    keys = [k for k in (err.key, *err.related) if k]
    if not keys:
        return err
    by_override = [k for k in keys if any(_touches(k, p) for p in overridden)]
    in_file = [k for k in keys if raw is not None and _lookup(raw, k.split(".")) is not None]
    key = (by_override or in_file or keys)[0]
    if not by_override:
        return err if key == err.key else _repointed(err, key, "", raw, config)
    path = next(p for p in overridden if _touches(key, p))
    if key == err.key and not (path.startswith(key + ".") and isinstance(err.value, dict)):
        return ConfigError(err.message, err.source, err.key, err.value, overridden[path], err.related)
    if key == err.key:  # a check of a whole table's value: name the overridden key in it
        return ConfigError(err.message, err.source, path, _value(path, raw, config),
                           overridden[path], err.related)
    return _repointed(err, key, overridden[path], raw, config)


def _value(key: str, raw: dict | None, config: TaskConfig | None) -> Any:
    table = _to_toml(TaskConfig, config) if config is not None else _merge(DEFAULTS, raw or {})
    return _lookup(table, key.split("."))


def _repointed(err: ConfigError, key: str, origin: str, raw, config) -> ConfigError:
    return ConfigError(f"then {err.key} = {err.value!r} {err.message}", err.source, key,
                       _value(key, raw, config), origin,
                       (err.key, *(k for k in err.related if k != key)))


def parse_toml(text: str, source: str = "<config>") -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"not valid TOML: {err}", source) from None


def parse_override(item: str) -> tuple[list[str], Any]:
    """`section.key=value` -> (["section", "key"], value); the value is read as TOML (numbers,
    booleans, arrays, quoted strings) and otherwise taken as a bare string."""
    if "=" not in item:
        raise ConfigError(f"override {item!r} is not of the form section.key=value", "--set")
    path, text = item.split("=", 1)
    keys = [k.strip() for k in path.split(".") if k.strip()]
    if not keys:
        raise ConfigError(f"override {item!r} has no key", "--set")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    return keys, value


def apply_overrides(raw: dict, overrides: list[str]) -> dict:
    """Return a copy of `raw` with every `section.key=value` override set."""
    out = _deep_copy(raw)
    for item in overrides:
        keys, value = parse_override(item)
        node = out
        for k in keys[:-1]:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise ConfigError(f"cannot set {'.'.join(keys)}: {k} is not a table", "--set")
        node[keys[-1]] = value
    return out


def _expected_length(loc: tuple) -> int:
    known = _lookup(DEFAULTS, loc)
    if known is not None:
        return len(known)
    # A table the defaults leave out (start.box, start.shell): the length of its tuple type.
    cls: Any = TaskConfig
    for key in loc:
        keys = _keys(cls) if _is_settings(cls) else {}
        if key not in keys:
            return 0
        name, f = keys[key]
        types_ = _field_types(cls)
        if f is None and name != key:  # a FLAT part's key
            cls, name = types_[name], _keys(types_[name])[key][0]
            types_ = _field_types(cls)
        cls = types_[name]
    args = typing.get_args(cls)
    return len(args) if typing.get_origin(cls) is tuple and Ellipsis not in args else 0


def _merge(base: dict, over: dict) -> dict:
    out = _deep_copy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _deep_copy(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _deep_copy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deep_copy(v) for v in d]
    return d


def to_toml(config: TaskConfig) -> str:
    """The resolved config as TOML (None values dropped), so a run can be repeated from it.
    With a calibration file, the default ``camera.distortion`` (zeros) is left out: the file
    gives the lens (fx, fy, cx, cy are None then, so they are not written either)."""
    table = _to_toml(TaskConfig, config)
    if config.camera.calibration_file and not any(config.camera.distortion):
        table["camera"].pop("distortion", None)
    return tomli_w.dumps(table)


def override_origins(overrides: list[str], origin: str = "from --set",
                     origins: dict[str, str] | None = None) -> dict[str, str]:
    """Dotted key -> origin of each ``section.key=value`` override (``origins`` names some,
    e.g. {"run.seed": "from --seed"}; the rest get ``origin``)."""
    keys = (".".join(parse_override(item)[0]) for item in overrides)
    return {key: (origins or {}).get(key, origin) for key in keys}


def load_text(text: str, source: str = "<config>", overrides: list[str] | None = None,
              origin: str = "from --set", origins: dict[str, str] | None = None) -> TaskConfig:
    """The validated config of a task file's text with ``section.key=value`` overrides; an
    error caused by an override names it with its origin (``origin``, or ``origins[key]``)."""
    raw = parse_toml(text, source)
    if overrides:
        raw = apply_overrides(raw, overrides)
    return validate(raw, source, override_origins(overrides or [], origin, origins))

