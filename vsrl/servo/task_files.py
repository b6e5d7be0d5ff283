"""Did-you-mean for a task or sweep file that does not exist: the closest names among the
repository's tasks/*.toml (or tasks/sweeps/*.toml) and the files beside the path given."""

from __future__ import annotations

import difflib
import os
from pathlib import Path

from vsrl.util.provenance import REPO_ROOT

TASKS_DIR = REPO_ROOT / "tasks"
SWEEPS_DIR = TASKS_DIR / "sweeps"


def _shown(path: Path) -> str:
    """``path`` relative to the working folder when it is below it, else absolute."""
    try:
        rel = os.path.relpath(path)
    except ValueError:  # another drive
        return str(path)
    return rel if not rel.startswith("..") else str(path)


def suggestions(path: str | Path, folder: Path = TASKS_DIR, n: int = 1) -> list[str]:
    """Existing .toml files whose names are close to ``path``'s (a path, or a bare name such
    as ``6_3_hybird``), among ``folder``'s and those beside ``path``; as the user would type
    them (relative to the working folder when below it)."""
    given = Path(path)
    stem = given.name.removesuffix(".toml")
    files: dict[str, Path] = {}
    for where in (folder, given.parent):
        if where.is_dir():
            for f in sorted(where.glob("*.toml")):
                files.setdefault(str(f.resolve()), f)
    by_stem: dict[str, list[Path]] = {}
    for f in files.values():
        by_stem.setdefault(f.stem, []).append(f)
    close = difflib.get_close_matches(stem, list(by_stem), n=n, cutoff=0.6)
    return [_shown(f.resolve()) for s in close for f in by_stem[s][:1]]


def did_you_mean(path: str | Path, folder: Path = TASKS_DIR) -> str:
    """"; did you mean tasks/6_3_hybrid.toml?" for a missing ``path``, "" if nothing is close."""
    close = suggestions(path, folder)
    return f"; did you mean {close[0]}?" if close else ""


def not_found(path: str | Path, what: str = "task config", folder: Path = TASKS_DIR) -> str:
    """"PATH: task config not found; did you mean tasks/6_3_hybrid.toml?"."""
    return f"{path}: {what} not found{did_you_mean(path, folder)}"
