"""`vsrl bench ros`: what ROS 2 adds to one control iteration (docs/bench/ros.md).

Two loops of the same task, seed and image size, in one run:

- in-process: ``vsrl.run``'s loop (:func:`vsrl.servo.episode.run_episode` on the task's
  ServoEnv and controller, recording off); the iteration time is the wall time between two
  consecutive rows (the ``progress`` callback).
- ROS lockstep: ``vsrl ros sim`` and ``vsrl ros servo`` in two processes over loopback DDS
  (both through vsrl.ros.network's loopback profile); per iteration the sim steps, renders and
  publishes, the servo measures, computes and answers with a twist. The iteration time is the
  wall time between two consecutive ``/vsrl_servo/status`` messages (a 20-byte string the servo
  publishes after each twist) seen by this process, a third, passive participant.

Added per iteration = median ROS - median in-process [ms]; with ``--repeats N`` the loops
alternate and each ROS run is set against the in-process runs before and after it (Row). Every
UDP/TCP socket of the sim and servo processes is read from /proc while they run and must be on
127.0.0.1 / ::1.

Transports: ``shm`` is the project's loopback profile (vsrl/ros/fastdds_loopback.xml: Fast DDS's
shared-memory transport, segments in /dev/shm and no sockets of its own, with UDPv4 on 127.0.0.1
for discovery); ``udp`` is vsrl/ros/fastdds_loopback_udp.xml, UDPv4 on 127.0.0.1 only, selected
by ``VSRL_ROS_TRANSPORT=udp`` (vsrl.ros.network.profile_for).

``side_by_side(...)`` runs both loops on the same seed to the episode's end and draws their
error norms and image trajectories (docs/ros_side_by_side.png): IBVS on 6.1.1 with exact and with
rendered features, the hybrid on 6.3.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .common import REPO_ROOT, load_task, machine, prepare_process

TASK = REPO_ROOT / "tasks" / "6_1_1_ideal_qlearning.toml"
#: IBVS from Table 1's start: lambda = 0.008 (the paper's) keeps it running for thousands of
#: iterations, so every timed iteration is a mid-episode one.
SETTINGS = ('controller.kind="ibvs"', 'run.rerun="off"', "run.figures=false")
SIZES = ((640, 480), (177, 144))
SOURCES = ("pixels", "exact")
TRANSPORTS = ("shm", "udp")
#: the first iterations (DDS matching, first renders, caches) are not timed.
WARMUP = 5


@dataclass
class Row:
    """Per-iteration medians [ms] of one configuration, and the ROS runs' checks.

    With ``repeats`` > 1 the in-process and ROS loops alternate (in-process, ROS, in-process,
    ROS, ..., in-process) and each ROS run is set against the mean of the two in-process runs
    around it: ``added_runs_ms`` holds one such difference per ROS run and ``added_ms`` is their
    median. On a shared machine whose speed drifts by tens of percent within minutes, that
    pairing is what keeps the difference from measuring the drift."""

    size: tuple
    source: str
    transport: str
    inprocess_ms: float  # median over the in-process runs of each run's median
    ros_ms: float  # the same over the ROS runs
    inprocess_p90_ms: float
    ros_p90_ms: float
    #: CPU time per iteration [ms], mean over the timed iterations: the in-process loop's
    #: process, and the sim's plus the servo's (both processes, every thread). Unlike the wall
    #: times, these barely move with the load of a shared machine.
    inprocess_cpu_ms: float
    ros_cpu_ms: float
    iterations: int
    ros_iterations: int
    sockets: int  # UDP/TCP sockets seen in the sim and servo processes (all loopback)
    added_runs_ms: list = field(default_factory=list)  # per ROS run: ROS - in-process around it
    added_cpu_runs_ms: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def added_ms(self) -> float:
        return float(np.median(self.added_runs_ms))

    @property
    def added_cpu_ms(self) -> float:
        return float(np.median(self.added_cpu_runs_ms))


def _overrides(size, source, extra=()) -> list[str]:
    w, h = size
    # The NN-RL grid is validated even for IBVS: 8 px cells (Section 7's) on a small image.
    grid = ["rl.cell_px=8"] if w < 640 else []
    return [*SETTINGS, f'features.source="{source}"', f"scene.width={w}", f"scene.height={h}",
            *grid, *extra]


# -- the in-process loop -------------------------------------------------------------------
def inprocess_loop(task: Path, overrides: list[str], seed: int, iterations: int):
    """``vsrl.run``'s loop for ``iterations`` iterations: (per-iteration times [s], CPU seconds
    of this process at each row, result)."""
    from vsrl.servo.build import build_episode
    from vsrl.servo.episode import run_episode

    cfg = load_task(task, [*overrides, f"run.seed={seed}",
                           f"controller.max_iterations={iterations}"])
    ep = build_episode(cfg, str(task))
    stamps: list[float] = []
    cpu: list[float] = []

    def progress(k, e, info):
        stamps.append(time.perf_counter())
        cpu.append(time.process_time())

    try:
        result = run_episode(ep.env, ep.controller, seed=seed, progress=progress)
    finally:
        ep.close()
    return np.diff(stamps), np.asarray(cpu), result


def cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] of process ``pid``, all its threads (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# -- the ROS loop --------------------------------------------------------------------------
class NetworkViolation(RuntimeError):
    """A ROS process of the bench held a socket bound beyond loopback."""


def _domain_id() -> int:
    return (os.getpid() * 53) % 90 + 5


def ros_loop(task: Path, overrides: list[str], seed: int, iterations: int,
             transport: str = "shm", out: Path | None = None, timeout: float = 300.0):
    """The sim and servo nodes in two processes, lockstep, for ``iterations`` iterations:
    (per-iteration times [s], CPU seconds of sim + servo at the statuses WARMUP and
    iterations - 1 (NaN at the others), number of sockets checked, the servo's output folder)."""
    from vsrl.ros import network
    from vsrl.util.sockets import sockets_of, violations

    domain = _domain_id()
    base = dict(os.environ)
    base.pop(network.TRANSPORT_VARIABLE, None)
    if transport == "udp":
        base[network.TRANSPORT_VARIABLE] = "udp"
    env = network.subprocess_environment(domain, base=base)
    # The listener below (this process) keeps this process's profile: it only hears the
    # small status strings, and discovery runs over UDP on 127.0.0.1 in both profiles.
    settings = [arg for item in overrides for arg in ("--set", item)] + ["--seed", str(seed)]
    out = Path(out or tempfile.mkdtemp(prefix="vsrl-bench-ros-"))
    out.mkdir(parents=True, exist_ok=True)
    servo = subprocess.Popen([sys.executable, "-m", "vsrl.ros", "servo", str(task), *settings,
                              "--max-iterations", str(iterations), "--out", str(out),
                              "--no-figures", "--domain-id", str(domain), "--log-level", "WARNING"],
                             cwd=REPO_ROOT, env=env, stdout=(out / "servo.log").open("w"),
                             stderr=subprocess.STDOUT, text=True)
    stamps: list[float] = []
    cpu: list[float] = []
    checked, bad = 0, []
    context = node = executor = None
    sim = None
    try:
        rclpy = network.import_rclpy()
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String

        from vsrl.ros.servo_node import STATUS

        context = network.new_context(domain)
        node = rclpy.create_node(f"vsrl_bench_{domain}", context=context)
        # The nodes' executor: this third participant's own wake-ups share the two cores.
        executor = network.executor(context)
        executor.add_node(node)
        def on_status(msg):
            stamps.append(time.perf_counter())
            # The CPU clocks only where the timing starts and ends (the rows between are NaN):
            # reading /proc at every row was this process's own share of the two cores.
            cpu.append(float("nan"))
            if len(stamps) - 1 in (WARMUP, iterations - 1):
                try:
                    cpu[-1] = cpu_seconds(servo.pid) + cpu_seconds(sim.pid)
                except (FileNotFoundError, ProcessLookupError):  # a node ended: run over
                    pass

        sub = node.create_subscription(
            String, STATUS, on_status, QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
        deadline = time.monotonic() + timeout
        # The sim starts once this listener hears the servo (which waits for its first image),
        # so that no iteration goes by before DDS has matched them.
        while sub.get_publisher_count() == 0 and servo.poll() is None:
            if time.monotonic() > deadline:
                raise RuntimeError("the servo node's status topic never matched")
            executor.spin_once(timeout_sec=0.05)
        sim = subprocess.Popen([sys.executable, "-m", "vsrl.ros", "sim", str(task), *settings,
                                "--domain-id", str(domain), "--log-level", "WARNING"],
                               cwd=REPO_ROOT, env=env, stdout=(out / "sim.log").open("w"),
                               stderr=subprocess.STDOUT, text=True)
        next_check = 0.0
        while servo.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() >= next_check:
                next_check = time.monotonic() + 1.0
                for proc in (sim, servo):
                    try:
                        held = sockets_of(proc.pid)
                    except (FileNotFoundError, ProcessLookupError):
                        continue
                    checked = max(checked, len(held))
                    bad += [s for s in held if not s.loopback]
        for proc in (sim, servo):  # once more, the processes still up
            if proc.poll() is None:
                bad += violations(proc.pid)
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        if context is not None:
            context.try_shutdown()
        procs = [proc for proc in (servo, sim) if proc is not None]
        for proc in procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    if bad:
        raise NetworkViolation(f"sockets beyond loopback: {bad}")
    if servo.returncode not in (0, 3):
        raise RuntimeError(f"servo node exited {servo.returncode}; logs in {out}:\n"
                           + (out / "servo.log").read_text())
    # One status per row, then one for the observation that ended the budget (no row): the
    # intervals between rows, as the in-process loop's.
    return np.diff(stamps[:iterations]), np.asarray(cpu[:iterations]), checked, out


def measure(task: Path, size, source: str, transports, iterations: int, seed: int,
            repeats: int = 1, settings=()) -> list[Row]:
    """One row per transport, from ``repeats`` ROS runs each, alternated with ``repeats`` + 1
    in-process runs (see :class:`Row` for how they are paired). ``settings``: further
    ``KEY=VALUE`` overrides for both loops (e.g. ``depth.mode="pnp"``, as on a real camera)."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    overrides = _overrides(size, source, settings)
    ms = lambda t, q: 1e3 * float(np.percentile(t[WARMUP:], q))
    # CPU per iteration from the row after the warm-up to the last one
    cpu_ms = lambda c: 1e3 * float(c[-1] - c[WARMUP]) / (len(c) - 1 - WARMUP)
    inproc = [inprocess_loop(task, overrides, seed, iterations)]
    result = inproc[0][2]
    ros = {transport: [] for transport in transports}  # transport -> [(times, cpu, sockets, out)]
    for _ in range(repeats):
        for transport in transports:
            ros[transport].append(ros_loop(task, overrides, seed, iterations, transport))
        inproc.append(inprocess_loop(task, overrides, seed, iterations))
    if min(len(t) for t, _, _ in inproc) <= WARMUP or min(
            len(run[0]) for runs in ros.values() for run in runs) <= WARMUP:
        raise RuntimeError(f"too few iterations to time ({iterations}; {WARMUP} are warm-up)")
    in_ms = [ms(t, 50) for t, _, _ in inproc]
    in_cpu = [cpu_ms(c) for _, c, _ in inproc]
    around = lambda values, i: (values[i] + values[i + 1]) / 2  # the in-process runs around run i
    rows = []
    for transport, runs in ros.items():
        notes = []
        for _, _, _, out in runs:
            summary = json.loads((out / "summary.json").read_text())
            if summary["status"] != result.status or abs(summary["iterations"] - result.iterations) > 1:
                notes.append(f"ROS ended {summary['status']} after {summary['iterations']}, "
                             f"in-process {result.status} after {result.iterations}")
        ros_ms = [ms(t, 50) for t, _, _, _ in runs]
        ros_cpu = [cpu_ms(c) for _, c, _, _ in runs]
        rows.append(Row(size=tuple(size), source=source, transport=transport,
                        inprocess_ms=float(np.median(in_ms)), ros_ms=float(np.median(ros_ms)),
                        inprocess_p90_ms=float(np.median([ms(t, 90) for t, _, _ in inproc])),
                        ros_p90_ms=float(np.median([ms(t, 90) for t, _, _, _ in runs])),
                        inprocess_cpu_ms=float(np.median(in_cpu)),
                        ros_cpu_ms=float(np.median(ros_cpu)),
                        iterations=len(inproc[0][0]) - WARMUP,
                        ros_iterations=len(runs[0][0]) - WARMUP,
                        sockets=max(run[2] for run in runs),
                        added_runs_ms=[v - around(in_ms, i) for i, v in enumerate(ros_ms)],
                        added_cpu_runs_ms=[v - around(in_cpu, i) for i, v in enumerate(ros_cpu)],
                        notes=notes))
    return rows


def _spread(values) -> str:
    return f"{min(values):.2f}-{max(values):.2f}" if len(values) > 1 else "-"


def format_rows(rows: list[Row]) -> str:
    lines = [(f"{'size':>9} {'features':>8} {'transport':>9} {'in-process':>10} {'ROS':>8} "
              f"{'added':>8} {'in p90':>8} {'ROS p90':>8} {'in CPU':>7} {'ROS CPU':>7} "
              f"{'added':>7} {'timed':>6} {'sockets':>7} {'added per run':>13}"),
             f"{'':>9} {'':>8} {'':>9} {'ms':>10} {'ms':>8} {'ms':>8} {'ms':>8} {'ms':>8} "
             f"{'ms':>7} {'ms':>7} {'CPU ms':>7} {'':>6} {'':>7} {'min-max ms':>13}"]
    for r in rows:
        lines.append(f"{r.size[0]:>4} x {r.size[1]:<3} {r.source:>8} {r.transport:>9} "
                     f"{r.inprocess_ms:>10.2f} {r.ros_ms:>8.2f} {r.added_ms:>8.2f} "
                     f"{r.inprocess_p90_ms:>8.2f} {r.ros_p90_ms:>8.2f} {r.inprocess_cpu_ms:>7.2f} "
                     f"{r.ros_cpu_ms:>7.2f} {r.added_cpu_ms:>7.2f} {r.ros_iterations:>6} "
                     f"{r.sockets:>7} {_spread(r.added_runs_ms):>13}"
                     + ("  " + "; ".join(r.notes) if r.notes else ""))
    return "\n".join(lines)


# -- side by side ----------------------------------------------------------------------------
SIDE_BY_SIDE = (  # (title, task, overrides)
    ("IBVS, 6.1.1, exact features", REPO_ROOT / "tasks" / "6_1_1_ideal_qlearning.toml",
     ('controller.kind="ibvs"', "ibvs.lam=0.05", 'features.source="exact"', 'run.rerun="off"')),
    ("IBVS, 6.1.1, rendered features", REPO_ROOT / "tasks" / "6_1_1_ideal_qlearning.toml",
     ('controller.kind="ibvs"', "ibvs.lam=0.05", 'features.source="pixels"', 'run.rerun="off"')),
    ("hybrid, 6.3, exact features", REPO_ROOT / "tasks" / "6_3_hybrid.toml",
     ('features.source="exact"', 'run.rerun="off"')),
)


def _csv(path: Path) -> dict:
    rows = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    return {name: np.atleast_1d(rows[name]) for name in rows.dtype.names}


def side_by_side(figure: Path, seed: int = 0, workdir: Path | None = None,
                 cases=SIDE_BY_SIDE) -> list[dict]:
    """Run each case with ``vsrl.run`` and over ROS (lockstep, same seed, to the episode's
    end) and draw error norm and image trajectories side by side into ``figure`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vsrl import run as vsrl_run

    workdir = Path(workdir or tempfile.mkdtemp(prefix="vsrl-ros-side-"))
    fig, axes = plt.subplots(len(cases), 2, figsize=(12, 4.6 * len(cases)), squeeze=False)
    results = []
    for row, (title, task, overrides) in enumerate(cases):
        ref = workdir / f"inproc{row}"
        settings = [arg for item in overrides for arg in ("--set", item)]
        vsrl_run.main([str(task), *settings, "--seed", str(seed), "--out", str(ref),
                       "--no-figures", "--quiet"])
        cfg = load_task(task, list(overrides))
        _, _, _, ros = ros_loop(task, list(overrides), seed, cfg.controller.max_iterations,
                             out=workdir / f"ros{row}", timeout=1800.0)
        a, b = _csv(ref / "trajectory.csv"), _csv(ros / "trajectory.csv")
        sa = json.loads((ref / "summary.json").read_text())
        sb = json.loads((ros / "summary.json").read_text())
        results.append({"case": title, "inprocess": (sa["status"], sa["iterations"]),
                        "ros": (sb["status"], sb["iterations"])})
        ax = axes[row][0]
        ax.plot(a["iteration"], a["error_norm"], lw=2.5, color="0.7",
                label=f"vsrl.run: {sa['status']}, {sa['iterations']} it.")
        ax.plot(b["iteration"], b["error_norm"], lw=1.0, color="C3", ls="--",
                label=f"ROS lockstep: {sb['status']}, {sb['iterations']} it.")
        ax.axhline(cfg.controller.tolerance_px, color="k", ls=":", lw=1,
                   label=f"controller.tolerance_px = {cfg.controller.tolerance_px:g}")
        ax.set(xlabel="iteration (1 s each)", ylabel="|s - s*| [px]",
               title=f"{task.stem}: {title}\nerror norm (Eq 1)")
        ax.set_yscale("log")
        ax.legend()
        ax = axes[row][1]
        n_points = sum(1 for name in a if name.startswith("u") and name[1:].isdigit())
        for i in range(n_points):
            ax.plot(a[f"u{i}"], a[f"v{i}"], lw=2.5, color="0.7",
                    label="vsrl.run" if i == 0 else None)
            ax.plot(b[f"u{i}"], b[f"v{i}"], lw=1.0, color="C3", ls="--",
                    label="ROS lockstep" if i == 0 else None)
        w, h = cfg.scene.width, cfg.scene.height
        ax.set(xlim=(0, w), ylim=(h, 0), aspect="equal", xlabel="u [px]", ylabel="v [px]",
               title=f"{task.stem}: {title}\nimage trajectories")
        ax.legend()
    fig.suptitle(f"in-process vsrl.run vs vsrl ros sim + vsrl ros servo (lockstep, seed {seed})")
    fig.tight_layout()
    figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=90)
    plt.close(fig)
    return results


# -- command line ------------------------------------------------------------------------------
def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m vsrl.bench ros", description=__doc__.split("\n")[0])
    p.add_argument("--task", type=Path, default=TASK)
    p.add_argument("--iterations", type=int, default=200, help="iterations per loop")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sizes", default="640x480,177x144")
    p.add_argument("--sources", default="pixels,exact", help="features.source values")
    p.add_argument("--transports", default="shm,udp")
    p.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                   help="a config override for both loops (repeatable), e.g. depth.mode=\"pnp\" "
                        "to time a servo that needs no true pose from the sim")
    p.add_argument("--repeats", type=int, default=1,
                   help="ROS runs per row, alternated with in-process runs (added = the median "
                        "of each ROS run minus the in-process runs around it)")
    p.add_argument("--side-by-side", type=Path, metavar="PNG",
                   help="instead: draw vsrl.run and the ROS pair side by side (IBVS 6.1.1 exact and "
                        "rendered, hybrid 6.3 exact) into this PNG")
    p.add_argument("--json", type=Path, help="also write the rows as JSON here")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    prepare_process(1)
    if args.side_by_side:
        for r in side_by_side(args.side_by_side, seed=args.seed):
            print(f"{r['case']}: vsrl.run {r['inprocess']}, ROS {r['ros']}")
        print(f"figure: {args.side_by_side}")
        return 0
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    if args.repeats < 1:
        print(f"error: --repeats must be >= 1, got {args.repeats}", file=sys.stderr)
        return 2
    from vsrl.servo.config import ConfigError

    try:  # a bad --set is told before any loop runs
        for source in args.sources.split(","):
            load_task(args.task, _overrides(sizes[0], source, args.settings))
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    rows = []
    print(f"ros bench: {args.task.name}, IBVS, {args.iterations} iterations per loop "
          f"({WARMUP} warm-up not timed), {args.repeats} ROS run(s) per row, seed {args.seed}"
          + (f", settings {' '.join(args.settings)}" if args.settings else "") +
          f"\nmachine: {machine()}")
    for source in args.sources.split(","):
        for size in sizes:
            new = measure(args.task, size, source, args.transports.split(","), args.iterations,
                          args.seed, args.repeats, args.settings)
            rows += new
            print("\n".join(format_rows(new).splitlines()[2:]), flush=True)
    print()
    print(format_rows(rows))
    print("added = ROS median - in-process median (wall time; with --repeats, the median over "
          "the ROS runs of each minus the in-process runs before and after it); added CPU = the "
          "same with the CPU time per iteration (sim + servo processes); target <= 3 ms at "
          "640 x 480")
    if args.json:
        args.json.write_text(json.dumps([{**r.__dict__, "added_ms": r.added_ms,
                                          "added_cpu_ms": r.added_cpu_ms} for r in rows],
                                        indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
