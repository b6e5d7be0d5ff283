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

The last line on stdout names the run folder (``outputs: DIR``; with --quiet it is the only
line, the folder alone, so ``out=$(vsrl run ... --quiet)`` works); errors go to stderr.

A run that fails leaves no folder that looks like a finished run:

* bad input found once the folder exists (a desired pose that does not see the target, an
  unreachable start, an area of interest leaving the grid, a --resume checkpoint that does
  not fit, ...; exit 2): the run never started, and what it wrote is removed again (its
  config.toml, and the folders it created if they are left empty);
* an unexpected error or a second Ctrl-C (exit 1 / 3): what was written stays for the
  post-mortem, with a summary.json of status "error" (or "aborted") and the message when the
  run got no summary of its own, and stderr says "run failed; partial output in DIR".

Messages name what the user typed: a mistyped key, section, value or task file gets the
closest known name ("did you mean scene.width?"), and a check across keys that fails because
of a --set names that override ("scene.width = 100 (from --set): then rl.area1_cells ...").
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
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar or summary table: print only the run folder (and errors)")
    p.add_argument("--resume", type=Path, metavar="CHECKPOINT",
                   help="continue online learning from a previous run's checkpoint.pt")
    return p.parse_args(argv)


def load_config(args):
    from vsrl.servo.config import ConfigError, load_text

    from vsrl.servo.task_files import not_found

    path = args.task
    if not path.is_file():
        raise BadInput(not_found(path))
    try:
        return load_text(path.read_text(), str(path), overrides(args), origins=FLAG_KEYS)
    except ConfigError as err:
        raise BadInput(str(err)) from None


#: Config keys that options set, and the option named when their value is bad.
FLAG_KEYS = {"run.seed": "from --seed", "run.rerun": "from --rerun",
             "controller.max_iterations": "from --max-iterations"}


def overrides(args) -> list[str]:
    """The run's ``section.key=value`` overrides: every --set, then --seed, --rerun and
    --max-iterations."""
    out = list(args.overrides)
    if args.seed is not None:
        out.append(f"run.seed={args.seed}")
    if getattr(args, "rerun", None) is not None:
        out.append(f'run.rerun="{args.rerun}"')
    if args.max_iterations is not None:
        out.append(f"controller.max_iterations={args.max_iterations}")
    return out


def prepare_out_dir(args, cfg) -> Path:
    return make_out_dir(args, cfg)[0]


def make_out_dir(args, cfg) -> tuple[Path, list[Path]]:
    """The run folder (--out, else logs/<task>/<timestamp>), made and checked writable, and
    the folders this call created, deepest first (removed again if the run fails on bad
    input)."""
    if args.out is not None:
        out = args.out
    else:
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")
        out = REPO_ROOT / "logs" / cfg.task.name / stamp
    created = [d for d in (out, *out.parents) if not d.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write_test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as err:
        raise BadInput(f"output folder {out} is not writable: {err}") from None
    return out, created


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
    out, created, had_config, cfg = None, [], False, None
    try:
        cfg = load_config(args)
        resume = read_checkpoint(args)
        out, created = make_out_dir(args, cfg)
        had_config = (out / "config.toml").exists()
        return run(cfg, args, out, resume)
    except BadInput as err:
        print(f"error: {err}", file=sys.stderr)
        if out is not None:  # the run never started: take back what it wrote
            _discard(out, created, had_config)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # a second Ctrl-C, or one before the loop could catch it
        print("interrupted", file=sys.stderr)
        if out is not None:
            _partial(out, cfg, "aborted", "a second Ctrl-C aborted the run")
        return EXIT_NOT_CONVERGED
    except Exception as err:  # noqa: BLE001 - last resort: report, exit 1
        traceback.print_exc()
        if out is not None:
            _partial(out, cfg, "error", f"{type(err).__name__}: {err}")
        return EXIT_UNEXPECTED


def _discard(out: Path, created: list[Path], had_config: bool) -> None:
    """Remove what a run that failed on bad input wrote: its config.toml (unless one was there
    before), then the folders it created, deepest first, while they are empty."""
    config = out / "config.toml"
    try:
        if config.exists() and not had_config:
            config.unlink()
        for folder in created:
            folder.rmdir()
    except OSError:  # not empty (something else writes there) or not ours: leave it
        pass
    if config.exists():
        print(f"note: {config} now holds this run's config; the run did not start", file=sys.stderr)


def _partial(out: Path, cfg, status: str, message: str) -> None:
    """A run that stopped on an unexpected error or an abort: keep its files, write a
    summary.json saying so if the run did not get to write its own, and say where."""
    import json

    summary = out / "summary.json"
    try:
        if not summary.exists():
            summary.write_text(json.dumps({
                "task": getattr(getattr(cfg, "task", None), "name", None), "status": status,
                "converged": False, "error": message, "output_dir": str(out)}, indent=2) + "\n")
    except OSError:
        pass
    print(f"run failed ({status}); partial output in {out}", file=sys.stderr)


def run(cfg, args, out: Path, resume: dict | None = None) -> int:
    import torch

    from vsrl.servo.build import build_episode
    from vsrl.servo.config import ConfigError, blame, override_origins
    from vsrl.servo.task_run import write_config
    from vsrl.sim.assets import AssetError
    from vsrl.sim.plants import PlantError

    # torch's worker threads fight llvmpipe's render threads: one is plenty here.
    torch.set_num_threads(1)
    write_config(cfg, out, str(args.task))
    try:
        # A resumed run starts from the checkpoint's network: no rehearsal warm start.
        ep = build_episode(cfg, str(args.task), rehearse=resume is None)
    except ConfigError as err:
        # The scene could not satisfy the config: name the --set that caused it, if one did.
        raise BadInput(str(blame(err, override_origins(overrides(args), origins=FLAG_KEYS),
                                 config=cfg))) from None
    except (AssetError, PlantError) as err:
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

    from vsrl.servo import checkpoint, registry, task_run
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

    two_step = registry.get(cfg.controller.kind).two_step  # only the hybrid has steps

    def progress(k, enorm, info):
        bar.update(1)
        if k % 10 == 1:
            bar.set_postfix(err=f"{enorm:.1f}px", ctrl=info.controller,
                            **({"step": info.step} if two_step else {}))

    try:
        outcome = task_run.servo(ep, out=out, recording=cfg.run.rerun,
                               figures=cfg.run.figures and not args.no_figures, progress=progress,
                               should_stop=lambda: interrupted["flag"], extra=resumed)
    finally:
        signal.signal(signal.SIGINT, previous)
        bar.close()
    if args.quiet:
        print(out)
    else:
        print(format_summary_table(outcome.summary, two_step=two_step))
        print(f"outputs: {out}")
    return EXIT_CONVERGED if outcome.result.converged else EXIT_NOT_CONVERGED


if __name__ == "__main__":
    sys.exit(main())
