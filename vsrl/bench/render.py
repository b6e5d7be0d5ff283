"""`python -m vsrl.bench render`: what the wrist-camera render costs against the scene's limit.

For every built-in scene with a wrist camera (models/scene_*.xml: the UR5's, the Panda's and
the free camera's, points and blobs) it times the episode's own render path
(`vsrl.sim.rendering.WristCamera`, as built by the task) on the full scene and on the same
scene reduced to the target alone (every geom but the target's deleted; same camera, lights,
visual settings and joint state), at 640 x 480 RGB (Section 6) and 177 x 144 greyscale
(Section 7), from the starts of Table 1 and Table 2 (and optionally Section 7). The ratio
full / target-only is how far the render is from the least the camera's view can cost.

A third variant, "backdrop", keeps the target and the floor plane (plain, as in the full scene)
and nothing else: every pixel outside the target is then shaded once by the simplest surface
there is. Its ratio to the target alone is the cost of covering the whole image at all on this
renderer (llvmpipe shades a few ns per pixel), which no choice of scenery can go below.

All variants are built first and then timed interleaved, round by round, so that the load of a
shared machine falls on all of them alike; compare figures within one run only.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .common import machine, prepare_process

#: Named start poses in the paper's frame o: position [m], roll/pitch/yaw [deg].
STARTS = {
    "table1": ((0.688, -0.7, -0.5), (5.0, -5.0, 5.0)),  # tasks/6_1_1_ideal_qlearning.toml
    "table2": ((0.6, -0.41, -0.5), (5.0, 40.0, -5.0)),  # tasks/6_2_1_calibration.toml
    "section7": ((0.72, -0.66, -0.2), (0.0, 0.0, 0.0)),  # tasks/7_1_experiment1.toml
}
#: (width, height, greyscale) as the tasks render them.
SIZES = {"640x480": (640, 480, False), "177x144": (177, 144, True)}


@dataclass
class RenderTiming:
    scene: str  # models/ file name
    start: str  # key of STARTS
    size: str  # key of SIZES
    full_ms: float  # median render time of the full scene [ms]
    target_ms: float  # median render time of the target-only scene [ms]
    backdrop_ms: float  # median render time of the target + plain floor plane [ms]
    samples: int  # renders timed per variant

    @property
    def ratio(self) -> float:
        return self.full_ms / self.target_ms

    @property
    def backdrop_ratio(self) -> float:
        return self.backdrop_ms / self.target_ms


def builtin_scenes() -> dict[str, tuple[str, str, str]]:
    """models/ scene file name -> (plant, target, robot) of every built-in scene with a wrist
    camera (the task can only build scenes it knows by plant, target and robot)."""
    from vsrl.sim import arms, assets

    found = {}
    for robot in arms.known_arms():
        for target, name in arms.get_arm(robot).scenes.items():
            found[name] = ("arm", target, robot)
    for (plant, target), name in assets.SCENES.items():
        found.setdefault(name, (plant, target, arms.DEFAULT_ARM))
    out = {}
    for name, key in sorted(found.items()):
        spec = assets.load_spec(assets.MODELS_DIR / name)
        if spec.camera("wrist_camera") is not None:
            out[name] = key
    return out


def target_geoms(path: Path, target_body: str = "target") -> set[str]:
    """Names of the geoms of `target_body` and its children in the scene of `path`."""
    import mujoco

    from vsrl.sim import assets

    spec = assets.load_spec(path)
    return {g.name for g in spec.body(target_body).find_all(mujoco.mjtObj.mjOBJ_GEOM)}


def reduced_physics(path: Path, keep) -> object:
    """The scene of `path` with every geom deleted whose name ``keep(name)`` rejects: same
    bodies, joints, camera, lights and visual settings, so the same qpos and mocap pose put the
    camera where it is in the full scene."""
    from dm_control.mujoco import wrapper as dm_wrapper

    from vsrl.sim import assets
    from vsrl.sim.task import ServoPhysics

    spec = assets.load_spec(path)
    for geom in list(spec.geoms):
        if not keep(geom.name):
            spec.delete(geom)
    return ServoPhysics.from_model(dm_wrapper.MjModel(spec.compile()))


def target_only_physics(path: Path, target_body: str = "target", also_keep: tuple[str, ...] = ()):
    """The scene of `path` reduced to the geoms of `target_body` and its children (and the
    geoms named in `also_keep`), see :func:`reduced_physics`."""
    keep = target_geoms(path, target_body) | set(also_keep)
    return reduced_physics(path, keep.__contains__)


def _state(physics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    d = physics.data
    return d.qpos.copy(), d.mocap_pos.copy(), d.mocap_quat.copy()


def _set_state(physics, state) -> None:
    d = physics.data
    d.qpos[:], d.mocap_pos[:], d.mocap_quat[:] = state
    d.qvel[:] = 0.0
    physics.forward()


def _time_interleaved(variants, rounds: int, frames: int) -> tuple[dict, dict]:
    """Render every (key, physics, camera, state) variant `frames` times a round, `rounds`
    rounds, in turn, so a shared machine's load falls on all alike. Returns each key's render
    times [s] (all but the first of each round's frames, which pays for switching GL context
    and scene state) and its first image."""
    samples: dict[tuple, list[float]] = {v[0]: [] for v in variants}
    images: dict[tuple, np.ndarray] = {}
    for _ in range(rounds):
        for key, physics, camera, state in variants:
            _set_state(physics, state)
            for i in range(frames):
                t0 = time.perf_counter()
                image = camera.render()
                dt = time.perf_counter() - t0
                if i:
                    samples[key].append(dt)
            images.setdefault(key, image)
    return samples, images


def run_render_benchmark(starts=("table1", "table2"), sizes=tuple(SIZES), rounds: int = 10,
                         frames: int = 4, scenes: list[str] | None = None) -> list[RenderTiming]:
    """Median render times of every (scene, start, size), full and target-only.

    Each round renders every variant `frames` times in a row and keeps all but the first (which
    pays for switching GL context and scene state); `rounds` * (`frames` - 1) samples each."""
    from vsrl.sim import assets
    from vsrl.sim.rendering import WristCamera
    from vsrl.sim.task import SceneConfig, make_environment

    table = builtin_scenes()
    names = [n for n in table if scenes is None or n in scenes]
    variants = []  # (key, physics, camera, state)
    keep_alive = []
    for name in names:
        plant, target, robot = table[name]
        env = make_environment(SceneConfig(plant=plant, target=target, robot=robot))
        reduced = target_only_physics(assets.MODELS_DIR / name)
        backdrop = target_only_physics(assets.MODELS_DIR / name, also_keep=("floor",))
        keep_alive.append((env, reduced, backdrop))
        for start in starts:
            xyz, rpy = STARTS[start]
            env.task.set_start_pose(xyz, rpy)
            env.reset()
            state = _state(env.physics)
            for size in sizes:
                w, h, grey = SIZES[size]
                for kind, physics in (("full", env.physics), ("target", reduced),
                                      ("backdrop", backdrop)):
                    variants.append(((name, start, size, kind), physics,
                                     WristCamera(physics, w, h, grey), state))
    samples, _ = _time_interleaved(variants, rounds, frames)
    out = []
    for name in names:
        for start in starts:
            for size in sizes:
                full, tgt, back = (samples[(name, start, size, k)]
                                   for k in ("full", "target", "backdrop"))
                out.append(RenderTiming(name, start, size, 1e3 * float(np.median(full)),
                                        1e3 * float(np.median(tgt)), 1e3 * float(np.median(back)),
                                        len(full)))
    for _, _, camera, _ in variants:
        camera.close()
    return out


#: The surroundings every built-in scene shares (models/world.xml); an arm's geoms are the rest.
SCENERY = ("floor", "table", "pedestal")
#: `--parts` variants, each a keep-rule on (geom name, target geom names).
PARTS = {
    "nothing drawn": lambda name, target: False,
    "target": lambda name, target: name in target,
    "target + floor": lambda name, target: name in target or name == "floor",
    "target + arm": lambda name, target: name not in SCENERY,
    "full": lambda name, target: True,
}


@dataclass
class PartTiming:
    scene: str
    start: str
    size: str
    part: str  # key of PARTS
    ms: float  # median render time [ms]
    samples: int
    background_pixels: int  # pixels left at the clear colour (nothing drawn there)


def run_render_parts(scene: str = "scene_arm_points.xml", starts=("table1", "table2"),
                     size: str = "640x480", rounds: int = 10, frames: int = 4) -> list[PartTiming]:
    """Render time of one scene built up part by part (`PARTS`): no geom at all (the scene
    update, clear and read-back every render pays), the target, the target and the floor, the
    target and the arm, everything. Interleaved like :func:`run_render_benchmark`; also counts
    the pixels no geom covers (the clear colour), so a reader sees what each part fills."""
    from vsrl.sim import assets
    from vsrl.sim.rendering import WristCamera
    from vsrl.sim.task import SceneConfig, make_environment

    plant, target, robot = builtin_scenes()[scene]
    path = assets.MODELS_DIR / scene
    names = target_geoms(path)
    env = make_environment(SceneConfig(plant=plant, target=target, robot=robot))
    physics = {part: reduced_physics(path, lambda n, rule=rule: rule(n, names))
               for part, rule in PARTS.items()}
    w, h, grey = SIZES[size]
    variants = []  # (key, physics, camera, state)
    for start in starts:
        env.task.set_start_pose(*STARTS[start])
        env.reset()
        state = _state(env.physics)
        for part, phys in physics.items():
            variants.append(((start, part), phys, WristCamera(phys, w, h, grey), state))
    samples, images = _time_interleaved(variants, rounds, frames)
    channels = 1 if grey else 3
    clear = {start: images[(start, "nothing drawn")].reshape(-1, channels)[0] for start in starts}
    empty = {(start, part): int(np.all(image.reshape(-1, channels) == clear[start], axis=1).sum())
             for (start, part), image in images.items()}
    for _, _, camera, _ in variants:
        camera.close()
    return [PartTiming(scene, start, size, part, 1e3 * float(np.median(samples[(start, part)])),
                       len(samples[(start, part)]), empty[(start, part)])
            for start in starts for part in PARTS]


def format_parts(rows: list[PartTiming]) -> str:
    lines = [f"{'start':<8} {'part':<15} {'ms':>8} {'/ target':>8} {'clear pixels':>13}"]
    by = {(r.start, r.part): r for r in rows}
    for r in rows:
        lines.append(f"{r.start:<8} {r.part:<15} {r.ms:8.2f} {r.ms / by[(r.start, 'target')].ms:8.2f} "
                     f"{r.background_pixels:13d}")
    return "\n".join(lines)


def format_table(rows: list[RenderTiming]) -> str:
    sizes = list(dict.fromkeys(r.size for r in rows))
    head = f"{'scene':<22} {'start':<8}" + "".join(
        f" | {s + ' full':>13} {'target':>7} {'ratio':>5} {'backdrop':>8} {'ratio':>5}" for s in sizes)
    lines = [head, "-" * len(head)]
    by = {(r.scene, r.start, r.size): r for r in rows}
    for scene, start in dict.fromkeys((r.scene, r.start) for r in rows):
        cells = "".join(f" | {by[scene, start, s].full_ms:10.2f} ms {by[scene, start, s].target_ms:7.2f}"
                        f" {by[scene, start, s].ratio:5.2f} {by[scene, start, s].backdrop_ms:8.2f}"
                        f" {by[scene, start, s].backdrop_ratio:5.2f}" for s in sizes)
        lines.append(f"{scene:<22} {start:<8}{cells}")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vsrl.bench render", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--starts", default="table1,table2",
                   help=f"comma-separated, of {', '.join(STARTS)} (default table1,table2)")
    p.add_argument("--sizes", default=",".join(SIZES), help=f"of {', '.join(SIZES)}")
    p.add_argument("--scenes", help="comma-separated models/ file names (default: all)")
    p.add_argument("--rounds", type=int, default=10)
    p.add_argument("--frames", type=int, default=4, help="renders per variant and round")
    p.add_argument("--parts", metavar="SCENE", nargs="?", const="scene_arm_points.xml",
                   help="instead: one scene (default scene_arm_points.xml) built up part by part "
                        "(nothing drawn, target, + floor, + arm, full) at the first of --sizes")
    p.add_argument("--json", type=Path, help="also write the report as JSON here")
    args = p.parse_args(sys.argv[1:] if argv is None else list(argv))
    starts, sizes = args.starts.split(","), args.sizes.split(",")
    for value, known, what in ((starts, STARTS, "start"), (sizes, SIZES, "size")):
        bad = [v for v in value if v not in known]
        if bad:
            p.error(f"unknown {what} {bad}; known: {sorted(known)}")
    known_scenes = builtin_scenes()
    unknown = [n for n in (args.scenes.split(",") if args.scenes else []) if n not in known_scenes]
    if unknown:
        p.error(f"unknown scene {unknown}; known: {sorted(known_scenes)}")
    if args.frames < 2 or args.rounds < 1:
        p.error("need --frames >= 2 (the first of each is not timed) and --rounds >= 1")
    if args.parts is not None and args.parts not in known_scenes:
        p.error(f"unknown scene {args.parts!r}; known: {sorted(known_scenes)}")
    prepare_process()
    if args.parts is not None:
        parts = run_render_parts(args.parts, starts, sizes[0], args.rounds, args.frames)
        print(machine())
        print(f"{args.parts} at {sizes[0]}, built up part by part; median of {parts[0].samples} "
              "renders each, interleaved; clear pixels = pixels no geom covers")
        print(format_parts(parts))
        if args.json:
            args.json.write_text(json.dumps({"machine": machine(), "parts": [asdict(r) for r in parts]},
                                            indent=2))
        return 0
    rows = run_render_benchmark(starts, sizes, args.rounds, args.frames,
                                args.scenes.split(",") if args.scenes else None)
    print(machine())
    print(f"wrist-camera render, median of {rows[0].samples} per variant, interleaved; "
          "target = the same scene with only the target's geoms; backdrop = target + the plain "
          "floor plane (every pixel shaded once)")
    print(format_table(rows))
    if args.json:
        args.json.write_text(json.dumps({"machine": machine(),
                                         "rows": [asdict(r) | {"ratio": r.ratio, "backdrop_ratio": r.backdrop_ratio}
                                                  for r in rows]},
                                        indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
