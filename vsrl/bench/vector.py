"""The batched free-camera environment's speed, and an IBVS success map over wide starts.

`python -m vsrl.bench vector` (issue 24 point 3), on one core (the process is pinned to one CPU
and the BLAS/OpenMP pools to one thread):

1. **env-steps per second**: ``vsrl.rl.vector_env.VectorServoEnv`` at N = 1, 64, 1024 (and N =
   1024 with the IBVS base of residual RL) against the single ``ServoGymEnv`` on the same task
   in the same run: ``tasks/wide.toml`` (free camera, exact features, shell starts drawn at
   every reset) with pixel noise ``--noise`` px, uniform random twists in [-1, 1]^6, observation
   "normalised", reward "dense", ``--max-steps`` steps per episode, autoresets included.
2. **IBVS success map**: ``--starts`` wide starts (seeds 1..N of tasks/wide.toml's shell, the
   single environment's starts for those seeds), batched IBVS (``vsrl.control.batch_ibvs``) to
   convergence or the task's budget (``vsrl.rl.vector_servo.run_controller``, the statuses of
   ``run_episode``), timed from building the batch to the last episode's end (and batched PBVS
   on the true pose from the same starts, ``vsrl.control.batch_pbvs``); a figure of the
   success rate against the start's distance, elevation and roll, and the status counts. A few
   of the starts (``--check``) are also run through ``ServoEnv`` + the registry's IBVS with
   ``run_episode``, and must end the same way after the same number of iterations.

``--map-set KEY=VALUE`` (repeatable) adds a second map on the task with those overrides (e.g. a
wider shell). ``--out FILE`` writes the markdown report (date, machine, commit, command) and the
figures beside it (FILE's stem + ``_map1.png``, ``_map2.png``).
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .common import REPO_ROOT, machine

TASK = "tasks/wide.toml"
SIZES = (1, 64, 1024)


def pin_one_core() -> str:
    """Run on one CPU with one BLAS/OpenMP thread; what was done, for the report."""
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = "1"
    done = ["OMP/OPENBLAS/MKL_NUM_THREADS=1"]
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
        done.append("threadpoolctl limit 1")
    except ImportError:
        pass
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        done.append(f"pinned to CPU {cpu}")
    return ", ".join(done)


# -- 1. throughput ------------------------------------------------------------------------------

@dataclass
class Throughput:
    label: str
    num_envs: int
    steps: int  # vector steps (each num_envs env-steps)
    seconds: float
    episodes: int

    @property
    def env_steps_per_s(self) -> float:
        return self.num_envs * self.steps / self.seconds


def _kwargs(max_steps: int) -> dict:
    return dict(observation="normalised", action="twist", reward="dense", max_steps=max_steps)


def single_throughput(overrides, steps: int, max_steps: int) -> Throughput:
    from vsrl.rl.gym_env import ServoGymEnv

    env = ServoGymEnv(TASK, overrides, **_kwargs(max_steps))
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps, 6)).astype(np.float32)
    env.reset(seed=1)
    episodes = 0
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
            episodes += 1
    seconds = time.perf_counter() - t0
    env.close()
    return Throughput("ServoGymEnv (single)", 1, steps, seconds, episodes)


def vector_throughput(overrides, num_envs: int, steps: int, max_steps: int,
                      base: str | None = None) -> Throughput:
    from vsrl.rl.vector_env import VectorServoEnv

    venv = VectorServoEnv(TASK, num_envs, overrides, base=base, **_kwargs(max_steps))
    rng = np.random.default_rng(0)
    venv.reset(seed=1)
    for _ in range(3):  # warm-up: first-call costs out of the timing
        venv.step(rng.uniform(-1, 1, size=(num_envs, 6)))
    actions = rng.uniform(-1, 1, size=(steps, num_envs, 6)).astype(np.float32)
    episodes = 0
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = venv.step(a)
        episodes += int(np.count_nonzero(term | trunc))
    seconds = time.perf_counter() - t0
    label = "VectorServoEnv" + (f", base={base}" if base else "")
    return Throughput(label, num_envs, steps, seconds, episodes)


# -- 2. the IBVS success map ----------------------------------------------------------------------

@dataclass
class SuccessMap:
    overrides: list
    shell: object  # the StartShell drawn from
    settings: str  # the IBVS and episode settings, for the report
    starts: int
    seconds: float
    status: np.ndarray
    iterations: np.ndarray
    distance: np.ndarray
    elevation_deg: np.ndarray
    roll_deg: np.ndarray
    env_steps: int
    check: list = field(default_factory=list)  # (seed, single status, iterations, batch status, iterations)
    single_episode_s: float = math.nan

    def counts(self) -> dict[str, int]:
        return dict(collections.Counter(self.status.tolist()).most_common())


def _shell_coordinates(start_oMc: np.ndarray, desired_oMc: np.ndarray, center: np.ndarray):
    """Distance [m], elevation [deg] and roll [deg] of starts (N, 4, 4) about the target's centre
    (the shell's parameters, read back from the poses; the roll up to the small tilts)."""
    R_d = desired_oMc[:3, :3]
    offset = start_oMc[:, :3, 3] - center
    d = np.linalg.norm(offset, axis=1)
    toward = (offset / d[:, None]) @ R_d  # in the desired camera's axes
    elevation = np.degrees(np.arccos(np.clip(-toward[:, 2], -1.0, 1.0)))
    z = -offset / d[:, None]
    x_ref = R_d[:, 0] - (z @ R_d[:, 0])[:, None] * z
    x_ref /= np.linalg.norm(x_ref, axis=1)[:, None]
    R_look = np.stack((x_ref, np.cross(z, x_ref), z), axis=2)
    M = R_look.transpose(0, 2, 1) @ start_oMc[:, :3, :3]
    roll = np.degrees(np.arctan2(M[:, 1, 0], M[:, 0, 0]))
    return d, elevation, roll


def ibvs_success_map(n_starts: int, n_check: int, overrides=(), solver: str = "normal") -> SuccessMap:
    from vsrl.control.batch_ibvs import BatchIBVS
    from vsrl.rl.gym_env import load_task
    from vsrl.rl.vector_servo import BatchServo, run_controller

    cfg, source = load_task(TASK, [*overrides, 'run.rerun="off"'])
    seeds = list(range(1, n_starts + 1))
    t0 = time.perf_counter()
    servo = BatchServo(cfg, n_starts, source)
    ibvs = BatchIBVS(cfg.ibvs, servo.intrinsics_ctrl, servo.uv_desired, servo.Z_desired, solver=solver)
    geometry = servo.geometry
    res = run_controller(servo, lambda s, m: ibvs.compute(s.uv[m], s.visible[m], s.depth[m]), seeds=seeds)
    seconds = time.perf_counter() - t0
    d, elev, roll = _shell_coordinates(res.start_oMc, geometry.desired_oMc, geometry.points_o.mean(axis=0))
    ib = cfg.ibvs
    gain = f"lam {ib.lam:g}" if ib.adaptive is None else f"adaptive gain {ib.adaptive}"
    settings = (f"{gain}, interaction \"{ib.interaction}\", depth \"{cfg.depth.mode}\" x "
                f"{cfg.depth.factor:g}, noise {cfg.disturbances.noise_sigma_px:g} px, tolerance "
                f"{cfg.controller.tolerance_px:g} px, budget {cfg.controller.max_iterations} iterations")
    out = SuccessMap(list(overrides), cfg.start.shape, settings, n_starts, seconds, res.status, res.iterations, d, elev, roll, int(res.steps.sum()))
    if n_check:
        from vsrl.servo import registry
        from vsrl.servo.env import ServoEnv
        from vsrl.servo.episode import run_episode

        env = ServoEnv(cfg, source)
        controller = registry.build(cfg, env.controller_context()).controller
        picks = np.linspace(0, n_starts - 1, n_check).astype(int)
        t0 = time.perf_counter()
        for i in picks.tolist():
            ep = run_episode(env, controller, seed=seeds[i])
            out.check.append((seeds[i], ep.status, ep.iterations, res.status[i], int(res.iterations[i])))
        out.single_episode_s = (time.perf_counter() - t0) / len(picks)
        env.close()
    return out


def pbvs_outcome(n_starts: int, overrides=()) -> tuple[dict, float, float]:
    """Batched PBVS (``vsrl.control.batch_pbvs``) on the true pose error from the same starts:
    (status counts, median iterations of the converged, seconds)."""
    from vsrl.control.batch_pbvs import pbvs, pose_error_from_poses
    from vsrl.rl.gym_env import load_task
    from vsrl.rl.vector_servo import BatchServo, run_controller

    cfg, source = load_task(TASK, [*overrides, 'run.rerun="off"'])
    t0 = time.perf_counter()
    servo = BatchServo(cfg, n_starts, source)
    desired, scale = servo.geometry.desired_oMc, cfg.depth.factor

    def law(s, m):
        R, t = pose_error_from_poses(s.R[m], s.p[m], desired, scale)
        return pbvs(R, t, s.uv[m], s.visible[m], s.uv_desired, cfg.ibvs)

    res = run_controller(servo, law, seeds=list(range(1, n_starts + 1)))
    seconds = time.perf_counter() - t0
    it = res.iterations[res.converged]
    return (dict(collections.Counter(res.status.tolist()).most_common()),
            float(np.median(it)) if len(it) else math.nan, seconds)


def plot_success_map(m: SuccessMap, path: Path) -> None:
    """The map's PNG: converged [%] per bin of start distance, elevation and roll, and per
    (distance, |roll|) cell. A bin with starts and none converged shows an "x" at 0
    (`vsrl.experiments.figure.rate_bars`); a cell without any start is grey, not 0 %."""
    from vsrl.experiments import figure as bars

    plt = bars.plt
    ok = m.status == "converged"
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.0))

    def rate(ax, x, bins, label):
        idx = np.clip(np.digitize(x, bins) - 1, 0, len(bins) - 2)
        n = np.bincount(idx, minlength=len(bins) - 1)
        k = np.bincount(idx, weights=ok, minlength=len(bins) - 1)
        centres = 0.5 * (bins[:-1] + bins[1:])
        bars.rate_bars(ax, centres, k, n, np.diff(bins) * 0.9, "tab:blue")
        ax.set_xlabel(label)
        ax.set_ylabel("converged [%]")
        ax.set_ylim(0, 105)
        ax.grid(alpha=0.3)

    sh = m.shell
    rate(axes[0], m.distance, np.linspace(*sh.distance_m, 9), "start distance to target centre [m]")
    rate(axes[1], m.elevation_deg, np.linspace(*sh.elevation_deg, 7), "elevation off the desired axis [deg]")
    roll = np.linspace(sh.roll_deg[0] - sh.tilt_deg, sh.roll_deg[1] + sh.tilt_deg, 13)
    rate(axes[2], m.roll_deg, roll, "roll about the optical axis [deg]")
    top = max(abs(sh.roll_deg[0]), abs(sh.roll_deg[1])) + sh.tilt_deg
    H, xe, ye = np.histogram2d(m.distance, np.abs(m.roll_deg), bins=(8, 9), range=(sh.distance_m, (0, top)))
    K, _, _ = np.histogram2d(m.distance[ok], np.abs(m.roll_deg[ok]), bins=(xe, ye))
    cells = np.ma.masked_where(H == 0, 100.0 * K / np.maximum(H, 1))
    axes[3].set_facecolor("0.85")  # the masked (empty) cells show the background
    im = axes[3].pcolormesh(xe, ye, cells.T, vmin=0, vmax=100, cmap="viridis")
    axes[3].set_xlabel("start distance to target centre [m]")
    axes[3].set_ylabel("|roll| [deg]")
    if (H == 0).any():
        axes[3].legend(handles=[bars.Patch(facecolor="0.85", edgecolor="0.5", label="no start drawn")],
                       loc="upper right", fontsize=8)
    fig.colorbar(im, ax=axes[3], label="converged [%]")
    if any(line.get_marker() == bars.NO_SUCCESS for ax in axes[:3] for line in ax.get_lines()):
        fig.legend(handles=[bars.key_handles()[0]], loc="upper right", fontsize=8)  # clear of the bars
    what = f" with {', '.join(m.overrides)}" if m.overrides else ""
    fig.suptitle(f"wide (tasks/wide.toml): batched IBVS from {m.starts} starts{what}: "
                 f"{int(ok.sum())} converged ({100 * ok.mean():.1f} %)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -- report ----------------------------------------------------------------------------------

def report(rows: list[Throughput], maps: list, command: str, pinning: str,
           figures: list, noise: float, max_steps: int, pbvs_rows=()) -> str:
    import datetime
    import platform

    from vsrl.util.provenance import git_commit

    single = next(r for r in rows if r.num_envs == 1 and r.label.startswith("ServoGymEnv"))
    lines = [
        "# Batched free-camera environment: speed and an IBVS success map",
        "",
        f"- date: {datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        f"- machine: {machine()}",
        f"- uname: {' '.join(platform.uname())}",
        f"- commit: {git_commit()}",
        f"- one core: {pinning}",
        f"- command: `{command}`",
        "",
        "## env-steps per second",
        "",
        f"`{TASK}` (free camera, exact features, a shell start drawn at every reset), pixel noise "
        f"{noise:g} px, uniform random twists in [-1, 1]^6, observation \"normalised\", reward "
        f"\"dense\", episodes of at most {max_steps} steps (autoresets inside the timing). One "
        "env-step is one control iteration of one camera.",
        "",
        "| environment | N | vector steps | episodes ended | env-steps/s | vs single |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r.label} | {r.num_envs} | {r.steps} | {r.episodes} | "
                     f"{r.env_steps_per_s:,.0f} | {r.env_steps_per_s / single.env_steps_per_s:.1f}x |")
    lines += ["", "At N = 1 the batch pays its few hundred numpy calls per step on one-element arrays, "
              "where the single environment runs scalar Python: it is built for N of tens to "
              "thousands. The IBVS base row is residual control (`base=\"ibvs\"`): batched Eq 5 "
              "inside every step."]
    for m, figure in zip(maps, figures):
        ok = m.status == "converged"
        it = m.iterations[ok]
        sh = m.shell
        title = "the task's shell" if not m.overrides else ", ".join(f"`{o}`" for o in m.overrides)
        lines += [
            "",
            f"## IBVS success map over wide starts: {title}",
            "",
            f"{m.starts} starts: seeds 1..{m.starts} of `{TASK}`'s shell"
            f"{' with ' + title if m.overrides else ''} (distance {sh.distance_m[0]:g}-{sh.distance_m[1]:g} m, "
            f"elevation {sh.elevation_deg[0]:g}-{sh.elevation_deg[1]:g} deg, azimuth "
            f"{sh.azimuth_deg[0]:g}-{sh.azimuth_deg[1]:g} deg, roll {sh.roll_deg[0]:g}-{sh.roll_deg[1]:g} "
            f"deg, tilt {sh.tilt_deg:g} deg; every point inside the image by the task's margin), "
            f"IBVS ({m.settings}), batched (`vsrl.control.batch_ibvs`, solver \"normal\") and "
            "run to each episode's end (`vsrl.rl.vector_servo.run_controller`, the endings of "
            "`run_episode`).",
            "",
            f"- wall time: **{m.seconds:.1f} s** (batch built, starts drawn, every episode to its "
            f"end; {m.env_steps:,} env-steps, {m.env_steps / m.seconds:,.0f} env-steps/s with IBVS)",
            "- statuses: " + ", ".join(f"{k} {v}" for k, v in m.counts().items()),
            (f"- converged: {int(ok.sum())} / {m.starts} ({100 * ok.mean():.2f} %), iterations "
             f"median {np.median(it):.0f}, 5-95 % [{np.percentile(it, 5):.0f}, {np.percentile(it, 95):.0f}]")
            if ok.any() else "- converged: 0",
        ]
        failed = ~ok
        if failed.any():
            lines.append(f"- the {int(failed.sum())} not converged: |roll| median "
                         f"{np.median(np.abs(m.roll_deg[failed])):.0f} deg (all starts: "
                         f"{np.median(np.abs(m.roll_deg)):.0f}), distance median "
                         f"{np.median(m.distance[failed]):.2f} m, elevation median "
                         f"{np.median(m.elevation_deg[failed]):.0f} deg")
        if m.check:
            same = sum(a[1] == a[3] and a[2] == a[4] for a in m.check)
            lines += [
                f"- cross-check: {len(m.check)} of the starts (evenly spread seeds) run through "
                f"`ServoEnv` + the registry's IBVS (`run_episode`): {same} / {len(m.check)} end "
                f"with the same status after the same number of iterations; a single episode "
                f"took {m.single_episode_s:.2f} s there, so the {m.starts} starts would take "
                f"~{m.single_episode_s * m.starts / 60:.0f} min one by one.",
            ]
        if figure:
            lines += ["", f"![success map]({figure})", "",
                      "Success rate [%] per bin of the start's distance, elevation and roll (read "
                      "back from the drawn pose; the roll up to the tilts), and over distance x |roll|. "
                      "An \"x\" at 0 is a bin whose starts all failed; a grey cell holds no start. "
                      "`--figures-only` redraws the maps alone (a few seconds; the report is left as "
                      "it is)."]
    if pbvs_rows:
        lines += ["", "## PBVS on the same starts", "",
                  "Batched PBVS (`vsrl.control.batch_pbvs`: the straight-line law and saturation of "
                  "`PBVS.compute`) on the true pose error (a perfect pose estimate; the single PBVS "
                  "runs PnP on the pixels, which is not batched), the [ibvs] gain and bounds, the "
                  "same seeds, one `run_controller` call each.", "",
                  "| starts | statuses | median iterations (converged) | wall time |",
                  "|---|---|---:|---:|"]
        for label, (counts, med, sec) in pbvs_rows:
            lines.append(f"| {label} | " + ", ".join(f"{k} {v}" for k, v in counts.items())
                         + f" | {med:.0f} | {sec:.1f} s |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vsrl.bench vector", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    p.add_argument("--env-steps", type=int, default=200_000,
                   help="env-steps timed per vector size (at least 50 vector steps)")
    p.add_argument("--single-steps", type=int, default=2000)
    p.add_argument("--max-steps", type=int, default=60)
    p.add_argument("--noise", type=float, default=5.0, help="pixel noise sigma [px]")
    p.add_argument("--starts", type=int, default=10_000, help="IBVS success map starts (0: skip)")
    p.add_argument("--check", type=int, default=20, help="starts cross-checked on ServoEnv")
    p.add_argument("--map-set", action="append", default=[], metavar="KEY=VALUE",
                   help="a second success map with these overrides of tasks/wide.toml")
    p.add_argument("--out", type=Path, help="markdown report (and FILE.png)")
    p.add_argument("--figures-only", action="store_true",
                   help="only the success maps (a few seconds) and their PNGs beside --out: "
                        "no throughput, no cross-check, the report left as it is")
    args = p.parse_args(argv)
    if args.figures_only:
        if not args.out or not args.starts:
            p.error("--figures-only needs --out (the PNGs go beside it) and --starts > 0")
        for i, overrides_map in enumerate([[]] + ([args.map_set] if args.map_set else [])):
            m = ibvs_success_map(args.starts, 0, overrides_map)
            png = args.out.with_name(f"{args.out.stem}_map{i + 1}.png")
            plot_success_map(m, png)
            print(f"{png}: {m.starts} starts, {m.counts()}", flush=True)
        return 0
    pinning = pin_one_core()
    overrides = [f"disturbances.noise_sigma_px={args.noise}"]
    rows = [single_throughput(overrides, args.single_steps, args.max_steps)]
    print(f"{rows[-1].label}: {rows[-1].env_steps_per_s:,.0f} env-steps/s", flush=True)
    for n in args.sizes:
        steps = max(50, args.env_steps // n)
        rows.append(vector_throughput(overrides, n, steps, args.max_steps))
        print(f"{rows[-1].label} N={n}: {rows[-1].env_steps_per_s:,.0f} env-steps/s", flush=True)
    big = max(args.sizes)
    rows.append(vector_throughput(overrides, big, max(50, args.env_steps // big), args.max_steps, base="ibvs"))
    print(f"{rows[-1].label} N={big}: {rows[-1].env_steps_per_s:,.0f} env-steps/s", flush=True)
    maps, figures = [], []
    variants = [[]] + ([args.map_set] if args.map_set else [])
    for i, overrides_map in enumerate(variants if args.starts else []):
        m = ibvs_success_map(args.starts, args.check, overrides_map)
        maps.append(m)
        print(f"IBVS success map {overrides_map}: {m.starts} starts in {m.seconds:.1f} s: {m.counts()}",
              flush=True)
        figure = None
        if args.out:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            png = args.out.with_name(f"{args.out.stem}_map{i + 1}.png")
            plot_success_map(m, png)
            figure = png.name
        figures.append(figure)
    pbvs_rows = []
    for overrides_map in (variants if args.starts else []):
        # The interaction matrix is IBVS's alone: PBVS runs on the shells.
        shell = [o for o in overrides_map if not o.startswith("ibvs.interaction")]
        label = "the task's shell" if not shell else ", ".join(f"`{o}`" for o in shell)
        pbvs_rows.append((label, pbvs_outcome(args.starts, shell)))
        print(f"PBVS {overrides_map}: {pbvs_rows[-1][1]}", flush=True)
    command = "python -m vsrl.bench vector " + shlex.join(sys.argv[2:] if argv is None else argv)
    text = report(rows, maps, command.strip(), pinning, figures, args.noise, args.max_steps, pbvs_rows)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
