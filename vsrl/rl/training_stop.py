"""Training you can stop and resume: a stop signal for Stable-Baselines3's ``learn`` and a
resume checkpoint of the model, for ``vsrl train`` and any other training recipe.

Stopping. :class:`GracefulStop` is a context manager: while it is active, the first SIGINT
(Ctrl-C) or SIGTERM sets :attr:`GracefulStop.requested`; a second one raises
``KeyboardInterrupt`` (the hard stop, as ``vsrl.run`` and ``vsrl.experiments.runner.StopSignals``
do). Its :meth:`GracefulStop.callback` is an SB3 callback that ends ``model.learn`` at the next
environment step once a stop is requested, so the recipe can then write what it has::

    from vsrl.rl.training_stop import GracefulStop, save_checkpoint, load_checkpoint

    with GracefulStop() as stop:
        model.learn(total_timesteps=n, callback=[my_callbacks..., stop.callback()],
                    reset_num_timesteps=False)
        status = "interrupted" if stop.requested else "done"
        ...write the policy, curves, logs...        # a second Ctrl-C here aborts at once
        save_checkpoint(model, run_dir / "logs")

Resuming. :func:`save_checkpoint` writes the model's state into a folder (the run folder's
``logs/``): ``checkpoint.pt``, every torch state dict SB3 saves for the algorithm (the policy
with its target networks, and its optimisers: ``model.get_parameters()``), written with
``torch.save`` and read back with ``torch.load(weights_only=True)`` (no pickled code runs:
SB3's own zip is not used, since loading it unpickles arbitrary objects); ``checkpoint.json``,
the counters (steps done, gradient updates, episodes, SB3's step-call count); and for
off-policy algorithms (DQN, SAC) ``replay_buffer.npz``, the replay buffer's arrays (numpy,
``allow_pickle=False``). :func:`load_checkpoint` puts them into a freshly built model of the
same algorithm, spaces and network (``CheckpointError`` naming the file otherwise); then
``model.learn(total_timesteps=remaining, reset_num_timesteps=False)`` continues the step
counter, SB3's schedules (learning rate, DQN's exploration) from where they were. What is not
carried over: the environment's episode in progress (a resumed segment starts a new episode),
and the random generators' states (a recipe re-seeds the resumed model; ``vsrl train`` uses
:func:`resume_seed`).
"""

from __future__ import annotations

import json
import signal
import sys
import threading
from pathlib import Path

import numpy as np

CHECKPOINT, COUNTERS, REPLAY = "checkpoint.pt", "checkpoint.json", "replay_buffer.npz"
FORMAT = "vsrl-sb3-checkpoint"
#: SB3's model attributes restored on resume (the step counter and what its schedules and
#: periodic updates count from).
_COUNTERS = ("num_timesteps", "_n_updates", "_episode_num", "_n_calls")
#: A replay buffer's arrays and scalars.
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


class CheckpointError(ValueError):
    """A resume checkpoint that cannot be read or does not fit the model; names the file."""


class GracefulStop:
    """While active (``with``), the first SIGINT/SIGTERM requests a stop, the second raises
    KeyboardInterrupt. Handlers are only installed in the main thread (elsewhere Python does
    not allow it; :meth:`request` still works). ``what`` names the work in the message."""

    def __init__(self, what: str = "training"):
        self.what = what
        self.requested = False
        self.aborted = False  # a second signal came
        self.signal: str | None = None  # name of the signal that requested the stop
        self._previous: dict = {}

    def request(self, reason: str = "request") -> None:
        """Request a stop without a signal (tests, other stop rules)."""
        self.requested, self.signal = True, self.signal or reason

    def _handle(self, signum, frame):
        if self.requested:
            self.aborted = True
            raise KeyboardInterrupt
        self.request(signal.Signals(signum).name)
        print(f"\n{self.signal}: stopping the {self.what} and saving it (again to abort)",
              file=sys.stderr, flush=True)

    def __enter__(self) -> "GracefulStop":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def check_abort(self) -> None:
        """Raise KeyboardInterrupt if a second signal came. Python runs a signal handler
        wherever the main thread happens to be, and an exception raised there can be lost (in a
        finaliser or callback whose errors are only printed, or caught by library code): a
        recipe calls this before it writes anything, so the abort holds either way."""
        if self.aborted:
            raise KeyboardInterrupt

    def callback(self):
        """An SB3 ``BaseCallback`` that ends ``learn`` at the next step once a stop is requested."""
        from stable_baselines3.common.callbacks import BaseCallback

        stop = self

        class StopOnRequest(BaseCallback):
            def _on_step(self) -> bool:
                stop.check_abort()
                return not stop.requested

        return StopOnRequest()


def resume_seed(seed: int, steps_done: int) -> int:
    """The seed of a segment resumed after ``steps_done`` steps of a run seeded ``seed``: a
    fresh stream (not the first segment's draws again), the same for the same run."""
    return int(np.random.SeedSequence([int(seed), int(steps_done)]).generate_state(1)[0] % 2**31)


def save_checkpoint(model, folder: Path, extra: dict | None = None) -> Path:
    """Write ``model``'s resume checkpoint into ``folder`` (created; files replaced
    atomically); ``extra``: JSON facts kept beside the counters (e.g. the run's arguments).
    Returns the folder."""
    import torch

    from vsrl.util.atomic_files import atomic_write

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    params = model.get_parameters()
    atomic_write(folder / CHECKPOINT, lambda f: torch.save(params, f))
    buffer = getattr(model, "replay_buffer", None)
    has_buffer = buffer is not None
    if has_buffer:
        arrays = {k: getattr(buffer, k) for k in _BUFFER_ARRAYS}
        arrays["pos_full"] = np.array([buffer.pos, int(buffer.full)], dtype=np.int64)
        atomic_write(folder / REPLAY, lambda f: np.savez(f, **arrays))
    counters = {k: int(getattr(model, k, 0)) for k in _COUNTERS}
    facts = {"format": FORMAT, "algorithm": type(model).__name__, "counters": counters,
             "replay_buffer": REPLAY if has_buffer else None, **(extra or {})}
    atomic_write(folder / COUNTERS, lambda f: f.write(json.dumps(facts, indent=2).encode()))
    return folder


def read_checkpoint_facts(folder: Path) -> dict:
    """The ``checkpoint.json`` of a resume checkpoint (CheckpointError naming it)."""
    path = Path(folder) / COUNTERS
    try:
        facts = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path}: no readable resume checkpoint: {err}") from None
    if not isinstance(facts, dict) or facts.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a vsrl training checkpoint (no format tag {FORMAT!r})")
    return facts


def load_checkpoint(model, folder: Path) -> dict:
    """Restore ``model`` (freshly built: same algorithm, spaces and network) from ``folder``;
    returns the facts of ``checkpoint.json``. CheckpointError naming the file on a missing,
    corrupt or mismatched one."""
    import torch

    folder = Path(folder)
    facts = read_checkpoint_facts(folder)
    if facts.get("algorithm") != type(model).__name__:
        raise CheckpointError(f"{folder / COUNTERS}: a {facts.get('algorithm')} checkpoint, "
                              f"not {type(model).__name__}")
    path = folder / CHECKPOINT
    try:
        params = torch.load(path, weights_only=True, map_location="cpu")
        model.set_parameters(params, exact_match=True, device="cpu")
    except Exception as err:  # noqa: BLE001 - unreadable or not this network: name the file
        raise CheckpointError(f"{path}: cannot restore the model from it: {err}") from None
    for key, value in facts["counters"].items():
        setattr(model, key, int(value))
    if facts.get("replay_buffer"):
        buffer = getattr(model, "replay_buffer", None)
        path = folder / facts["replay_buffer"]
        try:
            with np.load(path, allow_pickle=False) as data:
                for key in _BUFFER_ARRAYS:
                    if data[key].shape != getattr(buffer, key).shape:
                        raise ValueError(f"{key} has shape {data[key].shape}, the model's buffer "
                                         f"{getattr(buffer, key).shape}")
                    getattr(buffer, key)[...] = data[key]
                buffer.pos, buffer.full = int(data["pos_full"][0]), bool(data["pos_full"][1])
        except Exception as err:  # noqa: BLE001
            raise CheckpointError(f"{path}: cannot restore the replay buffer from it: {err}") from None
    return facts
