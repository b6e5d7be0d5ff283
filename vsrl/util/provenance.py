"""Where a result came from: the repository root, its git commit, and the machine it ran on.

Every committed study (Table 3, sweeps, benchmarks) records these beside its numbers, since a
timing or a seed-averaged figure means little without the code and the machine that made it.
"""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


def git_commit(root: Path = REPO_ROOT) -> str:
    """Short hash of HEAD, with " (uncommitted changes)" when tracked files differ from it;
    "unknown" outside a git checkout."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root,
                              capture_output=True, text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (head + " (uncommitted changes)" if dirty.strip() else head) if head else "unknown"


def machine() -> str:
    """One line naming the machine (CPU count, platform, GL backend) and its load average
    (timings on a shared machine mean little without it)."""
    load = ", load average %.1f %.1f %.1f" % os.getloadavg() if hasattr(os, "getloadavg") else ""
    return (f"{platform.node()} {platform.machine()}, {os.cpu_count()} CPUs, "
            f"{platform.system()} {platform.release()}, Python {platform.python_version()}, "
            f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}, "
            f"LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', '(Mesa default)')}{load}")


def machine_facts() -> dict:
    """The machine as a dict, for JSON results."""
    return {"node": platform.node(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "mujoco_gl": os.environ.get("MUJOCO_GL", "")}


def study_report(title: str, module: str, argv: list[str], commit: str, docstring: str,
                 body: str) -> str:
    """A study's markdown record: the title, the exact command (``python -m MODULE ARGV``), the
    UTC date, the commit (read before the study ran, so its own output does not count as a
    change) and the machine, then the module docstring's description (its text after the
    first two paragraphs, up to a "Results:" line) and the results."""
    import datetime as _dt

    command = " ".join(["python -m", module, *argv])
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    doc = docstring.split("\n\n", 2)[2].rsplit("\nResults:", 1)[0].strip()
    return f"# {title}\n\n`{command}` - {stamp}, commit {commit}, {machine()}\n\n{doc}\n\n{body}\n"
