"""Where a result came from: the code's commit, the machine, peak memory.

Reports, trained models and benchmarks record these so a figure can be
traced back to the code and hardware that produced it.
"""

from __future__ import annotations

import os
import platform
import resource
import subprocess
import sys
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]
"""The checkout this package was loaded from."""

GIT_TIMEOUT_S = 10
"""seconds: a git call that takes longer is given up (no commit is recorded)."""


def _git(*args: str) -> str:
    return subprocess.run(
        ["git", "-C", str(REPOSITORY), *args], capture_output=True, text=True, timeout=GIT_TIMEOUT_S, check=True
    ).stdout.strip()


def git_commit(short: bool = False) -> str:
    """Commit of the checkout, ``+dirty`` when tracked files have local changes.

    Returns ``"unknown"`` outside a git checkout or without git.
    """
    try:
        head = _git("rev-parse", "--short" if short else "--verify", "HEAD")
        dirty = _git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def machine() -> dict:
    """Platform, processor, CPU count and Python version of this machine."""
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
    }


def machine_line() -> str:
    """One line for benchmark output: machine and commit."""
    m = machine()
    return (f"machine: {m['platform']}, {m['processor']}, {m['cpus']} cpus, python {m['python']}; "
            f"commit {git_commit(short=True)}")


def peak_memory_mb() -> dict[str, float]:
    """Peak resident memory of this process and of its waited-for children, MB."""
    to_mb = 1024.0 if sys.platform != "darwin" else 1024.0 * 1024.0  # Linux reports KB, macOS bytes
    return {
        "self": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / to_mb,
        "children": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / to_mb,
    }
