"""Command line: `python -m vsrl.run TASK.toml [--set section.key=value ...] [--seed N]
[--out DIR] [--rerun off|save|spawn] [--max-iterations N] [--resume CHECKPOINT]`.

The only module that reads argv and files. Exit codes: 0 converged; 3 finished without
converging (iteration limit, target lost, safety halt, physics error, interrupted); 2 bad
input (message names the file, key and value; also an unreadable or mismatched checkpoint);
1 unexpected error.

Outputs in the run folder: config.toml (the resolved config), trajectory.csv, summary.json,
checkpoint.pt (learning runs: Q-network, optimiser state, sample database; written atomically),
recording.rrd (--rerun save), figures/. Ctrl-C stops the loop at the next iteration and still
writes them all (status interrupted); a second Ctrl-C aborts at once.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import signal
import sys
import traceback
from pathlib import Path

EXIT_CONVERGED, EXIT_UNEXPECTED, EXIT_BAD_INPUT, EXIT_NOT_CONVERGED = 0, 1, 2, 3
REPO_ROOT = Path(__file__).resolve().parents[1]


class BadInput(Exception):
    """Input problem reported with exit code 2 and no traceback."""


def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m vsrl.run", description=__doc__.split("\n\n")[0])
    p.add_argument("task", type=Path, help="task config (TOML), e.g. tasks/6_3_hybrid.toml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set disturbances.noise_sigma_px=5")
    p.add_argument("--seed", type=int, help="run seed (overrides run.seed)")
    p.add_argument("--out", type=Path, help="output folder (default logs/<task>/<timestamp>)")
    p.add_argument("--rerun", choices=["off", "save", "spawn"], help="rerun recording mode")
    p.add_argument("--max-iterations", type=int, help="iteration budget (overrides the config)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary table")
    p.add_argument("--resume", type=Path, metavar="CHECKPOINT",
                   help="continue online learning from a previous run's checkpoint.pt")
    return p.parse_args(argv)


def load_config(args):
    from vsrl.servo.config import ConfigError, load_text

    path = args.task
    if not path.is_file():
        raise BadInput(f"{path}: task config not found")
    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(f"run.seed={args.seed}")
    if args.rerun is not None:
        overrides.append(f'run.rerun="{args.rerun}"')
    if args.max_iterations is not None:
        overrides.append(f"controller.max_iterations={args.max_iterations}")
    try:
        return load_text(path.read_text(), str(path), overrides)
    except ConfigError as err:
        raise BadInput(str(err)) from None


def prepare_out_dir(args, cfg) -> Path:
    if args.out is not None:
        out = args.out
    else:
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")
        out = REPO_ROOT / "logs" / cfg.task.name / stamp
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write_test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as err:
        raise BadInput(f"output folder {out} is not writable: {err}") from None
    return out


def read_checkpoint(args):
    """The --resume checkpoint, read and checked before anything runs (None without it)."""
    if args.resume is None:
        return None
    from vsrl.servo.checkpoint import CheckpointError, read

    try:
        return read(args.resume)
    except CheckpointError as err:
        raise BadInput(str(err)) from None


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        cfg = load_config(args)
        resume = read_checkpoint(args)
        out = prepare_out_dir(args, cfg)
        return run(cfg, args, out, resume)
    except BadInput as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # a second Ctrl-C, or one before the loop could catch it
        print("interrupted", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    except Exception:  # noqa: BLE001 - last resort: report, exit 1
        traceback.print_exc()
        return EXIT_UNEXPECTED


def run(cfg, args, out: Path, resume: dict | None = None) -> int:
    import torch

    from vsrl.servo.build import build_episode
    from vsrl.servo.config import ConfigError
    from vsrl.servo.task_run import write_config
    from vsrl.sim.assets import AssetError
    from vsrl.sim.plants import PlantError

    # torch's worker threads fight llvmpipe's render threads: one is plenty here.
    torch.set_num_threads(1)
    write_config(cfg, out, str(args.task))
    try:
        # A resumed run starts from the checkpoint's network: no rehearsal warm start.
        ep = build_episode(cfg, str(args.task), rehearse=resume is None)
    except (ConfigError, AssetError, PlantError) as err:
        # Bad input only: anything else is a bug, reported with its traceback (exit 1).
        raise BadInput(str(err)) from None
    try:
        return _servo(cfg, args, out, resume, ep)
    finally:
        ep.close()


def _servo(cfg, args, out: Path, resume: dict | None, ep) -> int:
    """Run the built episode (``vsrl.servo.task_run``) under the progress bar and the Ctrl-C
    handler; print the summary table."""
    from tqdm import tqdm

    from vsrl.servo import checkpoint, task_run
    from vsrl.telemetry import format_summary_table

    agent = ep.controller.learner
    resumed = {}
    if resume is not None:
        if agent is None:
            raise BadInput(f"{args.resume}: --resume needs a learning controller, "
                           f"{args.task}: controller.kind = {cfg.controller.kind!r}")
        # Replaces whatever the rehearsal warm start put into the network and the database.
        try:
            checkpoint.apply(resume, agent)
        except checkpoint.CheckpointError as err:
            raise BadInput(str(err)) from None
        resumed = {"resumed_from": str(args.resume), "database_size_at_start": len(agent.database)}

    interrupted = {"flag": False}

    def on_sigint(signum, frame):
        # First Ctrl-C: finish the iteration and write every output; the next one aborts.
        interrupted["flag"] = True
        signal.signal(signal.SIGINT, signal.default_int_handler)

    previous = signal.signal(signal.SIGINT, on_sigint)
    bar = tqdm(total=cfg.controller.max_iterations, disable=args.quiet, unit="it",
               dynamic_ncols=True, desc=cfg.task.name)

    def progress(k, enorm, info):
        bar.update(1)
        if k % 10 == 1:
            bar.set_postfix(err=f"{enorm:.1f}px", step=info.step, ctrl=info.controller)

    try:
        outcome = task_run.servo(ep, out=out, recording=cfg.run.rerun,
                               figures=cfg.run.figures and not args.no_figures, progress=progress,
                               should_stop=lambda: interrupted["flag"], extra=resumed)
    finally:
        signal.signal(signal.SIGINT, previous)
        bar.close()
    if not args.quiet:
        print(format_summary_table(outcome.summary))
        print(f"outputs: {out}")
    return EXIT_CONVERGED if outcome.result.converged else EXIT_NOT_CONVERGED


if __name__ == "__main__":
    sys.exit(main())
