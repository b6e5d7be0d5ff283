"""Sweep files (TOML) and their expansion into points.

```toml
[sweep]
name = "robustness"                 # output folder logs/sweeps/<name>/ unless `out` is set
task = "tasks/6_3_hybrid.toml"      # base task (relative to the sweep file, the CWD or the repo)
mode = "grid"                       # "grid" or "random"
n = 20                              # random mode: number of draws
seed = 0                            # random mode: sampler seed
overrides = ["controller.max_iterations=2000"]   # applied to every point (optional)
split = "start"                     # optional: an axis whose levels summary.md and the
                                    # figure show apart instead of pooling them

[levels.controller.ibvs]            # a named axis; each level sets one or more keys
_task = "tasks/6_3_ibvs.toml"       # a level may swap the task file
"controller.kind" = "ibvs"

[grid]                              # key path -> values; every combination is a point
"run.seed" = { range = [0, 20] }    # or a plain list [0, 1, 2]

[random]                            # random mode: key path -> distribution, drawn n times
"disturbances.noise_sigma_px" = { uniform = [0.0, 10.0] }
"run.seed" = { int = [0, 1000] }    # integers in [lo, hi)
"depth.factor" = { choice = [0.3, 1.0, 3.0] }
```

Grid mode crosses the `[levels.*]` axes and the `[grid]` axes. Random mode draws n
combinations of the `[random]` keys and crosses them with the `[levels.*]` and `[grid]` axes,
so every controller sees the same draws (a paired comparison). A point is a list of
`key=value` overrides (values written as TOML). Its results are stored under a hash of its task
file path, its overrides and the task file's content (`Point.run_id`), stable across runs and
machines, which is what resuming relies on; editing a task file gives its points new ids.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomli_w

REPO_ROOT = Path(__file__).resolve().parents[2]
TASK_KEY = "_task"
#: Axes that summaries and figures always pool (or break down by), never show as a panel.
POOLED_AXES = ("controller", "run.seed", "draw")


class SweepError(ValueError):
    """The sweep file is invalid; the message names the file and the key."""


@dataclass(frozen=True)
class Point:
    """One episode of a sweep.

    labels: axis name -> level label (named levels) or value text (grid/random keys).
    task: task file path as written in the sweep (relative paths kept, part of the id).
    overrides: `key=value` strings for `vsrl.servo.config.load_text`.
    """

    labels: dict
    task: str
    overrides: tuple[str, ...]

    @property
    def id(self) -> str:
        """Hash of the task path and overrides (the point as written in the sweep)."""
        blob = json.dumps({"task": self.task, "overrides": list(self.overrides)}, sort_keys=True)
        return hashlib.sha1(blob.encode()).hexdigest()[:12]

    def run_id(self, task_sha1: str) -> str:
        """Hash of the point and of its task file's content (`task_digest`): the id results
        are stored under, so after a task file is edited a resumed sweep runs its points again
        instead of reusing results of the old task."""
        blob = json.dumps({"task": self.task, "overrides": list(self.overrides),
                           "task_sha1": task_sha1}, sort_keys=True)
        return hashlib.sha1(blob.encode()).hexdigest()[:12]


def task_digest(task_text: str) -> str:
    """sha1 of a task file's text, as `Point.run_id` takes it."""
    return hashlib.sha1(task_text.encode()).hexdigest()


@dataclass
class Sweep:
    name: str
    source: Path
    task: str
    mode: str
    points: list[Point] = field(default_factory=list)
    axes: list[str] = field(default_factory=list)
    out: Path | None = None
    #: An axis whose levels the summary and the figure keep apart (e.g. the start pose).
    split: str | None = None

    def level_order(self) -> dict[str, list[str]]:
        """Axis -> its level labels in the order the sweep file gives them (s0, s5, s10)."""
        order: dict[str, list[str]] = {}
        for pt in self.points:
            for axis, label in pt.labels.items():
                if label not in order.setdefault(axis, []):
                    order[axis].append(label)
        return order

    def resolve_task(self, task: str) -> Path:
        """Find a task path: relative to the sweep file, then the CWD, then the repo root."""
        p = Path(task)
        if p.is_absolute() and p.is_file():
            return p
        for base in () if p.is_absolute() else (self.source.parent, Path.cwd(), REPO_ROOT):
            if (base / p).is_file():
                return base / p
        from vsrl.servo.task_files import did_you_mean

        raise SweepError(f"{self.source}: task file {task!r} not found{did_you_mean(p)}")


def toml_value(value) -> str:
    """A value as one-line TOML (tomli_w breaks arrays over lines)."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).split("=", 1)[1].strip()


def override(key: str, value) -> str:
    """`key=value` with the value as TOML (strings quoted, lists bracketed)."""
    return f"{key}={toml_value(value)}"


def label_of(value) -> str:
    return json.dumps(value) if not isinstance(value, str) else value


def _values(source: Path, key: str, spec) -> list:
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{source}: grid.{key}: empty list")
        return spec
    if isinstance(spec, dict) and set(spec) == {"range"}:
        return list(range(*spec["range"]))
    raise SweepError(f"{source}: grid.{key}: expected a list or {{range = [start, stop]}}, got {spec!r}")


def _draw(source: Path, key: str, spec, rng: np.random.Generator):
    if isinstance(spec, list):
        spec = {"choice": spec}
    if not isinstance(spec, dict) or len(spec) != 1:
        raise SweepError(f"{source}: random.{key}: expected {{uniform|int|choice = [...]}}, got {spec!r}")
    (kind, arg), = spec.items()
    if kind == "uniform":
        return float(rng.uniform(arg[0], arg[1]))
    if kind == "int":
        return int(rng.integers(arg[0], arg[1]))
    if kind == "choice":
        return arg[int(rng.integers(len(arg)))]
    raise SweepError(f"{source}: random.{key}: unknown distribution {kind!r}")


def parse(text: str, source: Path) -> Sweep:
    """Parse a sweep file's text into a Sweep with its points expanded (in a stable order)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"{source}: not valid TOML: {err}") from None
    unknown = set(raw) - {"sweep", "grid", "random", "levels"}
    if unknown:
        raise SweepError(f"{source}: unknown tables {sorted(unknown)}")
    head = raw.get("sweep", {})
    for key in ("name", "task"):
        if key not in head:
            raise SweepError(f"{source}: sweep.{key}: missing key")
    mode = head.get("mode", "grid")
    if mode not in ("grid", "random"):
        raise SweepError(f"{source}: sweep.mode = {mode!r}: expected 'grid' or 'random'")
    if mode == "grid" and "random" in raw:
        raise SweepError(f"{source}: a [random] table needs sweep.mode = 'random'")
    common = [str(o) for o in head.get("overrides", [])]

    # Each axis: list of (label, task or None, overrides).
    axes: list[tuple[str, list[tuple[str, str | None, list[str]]]]] = []
    for axis, levels in raw.get("levels", {}).items():
        if not isinstance(levels, dict) or not levels:
            raise SweepError(f"{source}: levels.{axis}: expected tables of key = value")
        entries = []
        for label, table in levels.items():
            task = table.get(TASK_KEY)
            entries.append((label, task, [override(k, v) for k, v in table.items() if k != TASK_KEY]))
        axes.append((axis, entries))
    for key, spec in raw.get("grid", {}).items():
        axes.append((key, [(label_of(v), None, [override(key, v)]) for v in _values(source, key, spec)]))
    if mode == "random":
        n = int(head.get("n", 0))
        if n <= 0:
            raise SweepError(f"{source}: sweep.n: random mode needs n > 0")
        rng = np.random.default_rng(int(head.get("seed", 0)))
        keys = list(raw.get("random", {}))
        draws = []
        for i in range(n):
            vals = {k: _draw(source, k, raw["random"][k], rng) for k in keys}
            draws.append((f"draw {i}", None, [override(k, v) for k, v in vals.items()]))
        axes.append(("draw", draws))

    # The last axis varies slowest (usually the seed): any first part of a run then covers
    # every level of the other axes, so an interrupted sweep already compares them all.
    points = []
    for reversed_combo in itertools.product(*(entries for _, entries in reversed(axes))):
        combo = reversed_combo[::-1]
        task = head["task"]
        overrides = list(common)
        labels = {}
        for (axis, _), (label, level_task, level_overrides) in zip(axes, combo):
            labels[axis] = label
            task = level_task or task
            overrides += level_overrides
        points.append(Point(labels, task, tuple(overrides)))
    out = Path(head["out"]) if "out" in head else None
    names = [a for a, _ in axes]
    split = head.get("split")
    splittable = [a for a in names if a not in POOLED_AXES]
    if split is not None and split not in splittable:
        raise SweepError(f"{source}: sweep.split = {split!r}: expected one of the axes {splittable}")
    return Sweep(name=str(head["name"]), source=source, task=head["task"], mode=mode, points=points,
                 axes=names, out=out, split=split)


def load(path: Path) -> Sweep:
    path = Path(path)
    if not path.is_file():
        from vsrl.servo.task_files import SWEEPS_DIR, not_found

        raise SweepError(not_found(path, "sweep file", SWEEPS_DIR))
    return parse(path.read_text(), path)


def select(points: list[Point], only: list[str]) -> list[Point]:
    """Keep points whose labels match every `axis=label1,label2` filter."""
    keep = points
    for item in only:
        if "=" not in item:
            raise SweepError(f"--only {item!r}: expected axis=label[,label...]")
        axis, wanted = item.split("=", 1)
        labels = set(wanted.split(","))
        if keep and axis not in keep[0].labels:
            raise SweepError(f"--only {item!r}: no axis {axis!r} (axes: {list(keep[0].labels)})")
        keep = [p for p in keep if p.labels[axis] in labels]
    return keep
