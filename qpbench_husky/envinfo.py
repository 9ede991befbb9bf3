"""Environment metadata stored with every dataset and results file (CPU, versions, commit)."""

from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

__all__ = ["environment_metadata", "git_commit", "package_versions", "TRACKED_PACKAGES"]

#: Distributions whose versions matter to a result.
TRACKED_PACKAGES: tuple[str, ...] = (
    "qpbench-husky", "numpy", "scipy", "qpsolvers", "quadprog", "osqp", "proxsuite", "clarabel", "piqp",
    "daqp", "cvxpy", "highspy", "scs", "ecos", "cvxopt", "kvxopt", "qpalm", "pybullet", "pin", "pandas", "pyarrow")


def package_versions(names: tuple[str, ...] = TRACKED_PACKAGES) -> dict[str, str | None]:
    """Installed version of each distribution, None if absent."""
    out: dict[str, str | None] = {}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_commit(repo_dir: Path | None = None) -> str | None:
    """HEAD commit of the repository holding this package (with '-dirty' if the tree has changes),
    or None outside a git checkout."""
    where = repo_dir or Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True,
                             timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=where,
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + ("-dirty" if dirty else "")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass  # not Linux: fall back to what platform knows
    return platform.processor() or platform.machine()


def _read_first_line(path: str) -> str | None:
    try:
        return Path(path).read_text().splitlines()[0].strip()
    except (OSError, IndexError):
        return None


def environment_metadata() -> dict[str, Any]:
    """CPU model, cores, frequency governor (where readable), OS, Python, package versions,
    thread settings and git commit, as a JSON-serialisable dict."""
    return {
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpu_governor": _read_first_line("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor"),
        "cpu_max_freq_khz": _read_first_line("/sys/devices/system/cpu/cpu0/cpufreq/cpuinfo_max_freq"),
        "os": platform.platform(),
        "python": platform.python_version(),
        "packages": package_versions(),
        "threads": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                                    "MKL_NUM_THREADS")},
        "git_commit": git_commit(),
    }
