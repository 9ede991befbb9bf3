"""Environment metadata stored with every dataset and results file: CPU, versions, thread settings,
commit (layer: base)."""

from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

__all__ = ["environment_metadata", "git_commit", "package_versions", "thread_settings", "TRACKED_PACKAGES",
           "OUTPUT_PATHS", "write_record", "load_average"]

#: Distributions whose versions matter to a result.
TRACKED_PACKAGES: tuple[str, ...] = (
    "qpbench-husky", "numpy", "scipy", "qpsolvers", "quadprog", "osqp", "proxsuite", "clarabel", "piqp",
    "daqp", "cvxpy", "highspy", "scs", "ecos", "cvxopt", "kvxopt", "qpalm", "pyqpmad", "qpswift-sparse-bindings",
    "casadi", "pybullet", "pin", "pandas", "pyarrow")


def package_versions(names: tuple[str, ...] = TRACKED_PACKAGES) -> dict[str, str | None]:
    """Installed version of each distribution, None if absent."""
    out: dict[str, str | None] = {}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


#: Tracked paths that hold what the code writes (committed results and reports), not what decides
#: a result: a change there does not make the tree "dirty" (a regeneration rewrites them while it runs).
OUTPUT_PATHS: tuple[str, ...] = ("reports",)


def git_commit(repo_dir: Path | None = None) -> str | None:
    """HEAD commit of the repository holding this package, with '-dirty' if a tracked file outside
    :data:`OUTPUT_PATHS` differs from it (untracked files do not count), or None outside a git
    checkout."""
    where = repo_dir or Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True,
                             timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                *(f":(exclude){p}" for p in OUTPUT_PATHS)], cwd=where,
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


def thread_settings() -> dict[str, Any]:
    """Every thread variable and the thread pools actually loaded.

    Returns
    -------
    dict
        ``env``: each of :data:`qpbench_husky.threads.THREAD_ENV_VARS` -> its value (None when
        unset); ``pools``: ``threadpoolctl.threadpool_info()`` (one dict per loaded BLAS/OpenMP
        library: ``internal_api``, ``num_threads``, ``version``, ``filepath``...), the threads a
        timing really ran with.
    """
    from threadpoolctl import threadpool_info

    from .threads import THREAD_ENV_VARS

    pools = [{k: v for k, v in pool.items() if isinstance(v, (str, int, float, bool)) or v is None}
             for pool in threadpool_info()]
    return {"env": {var: os.environ.get(var) for var in THREAD_ENV_VARS}, "pools": pools}


def environment_metadata() -> dict[str, Any]:
    """The environment a result was produced in (no parameters).

    Returns
    -------
    dict
        JSON-serialisable: CPU model, cores, frequency governor and maximum frequency (where
        readable), OS, Python, package versions (:data:`TRACKED_PACKAGES`), thread settings
        (:func:`thread_settings`: ``threads`` every thread variable, ``threadpools`` the loaded
        pools), git commit and the load average when it was taken.
    """
    threads = thread_settings()
    return {
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpu_governor": _read_first_line("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor"),
        "cpu_max_freq_khz": _read_first_line("/sys/devices/system/cpu/cpu0/cpufreq/cpuinfo_max_freq"),
        "os": platform.platform(),
        "python": platform.python_version(),
        "packages": package_versions(),
        "threads": threads["env"],
        "threadpools": threads["pools"],
        "git_commit": git_commit(),
        # The 2-core VM's speed moves with other work: every result says how loaded it was.
        "load_average_1_5_15": load_average(),
    }


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages (Linux), None where unreadable."""
    try:
        return [float(v) for v in Path("/proc/loadavg").read_text().split()[:3]]
    except (OSError, ValueError):
        return None


def write_record(path: str | Path, result: Any, command: list[str], load_before: list[float] | None = None,
                 exit_status: int = 0) -> None:
    """Write a benchmark script's ``result`` (JSON-serialisable) to ``path`` as a record that a page
    can publish: the command, when it ran, the machine's load average before it started
    (``load_before``, from :func:`load_average`) and after (the 2-core VM's speed moves with load: a
    page says so beside every figure) and :func:`environment_metadata` (commit included)."""
    import json
    import time

    from .atomic import atomic_write_text

    record = {"command": command, "exit_status": exit_status,
              "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
              "load_average_before": load_before, "load_average_1_5_15": load_average(),
              "environment": environment_metadata(), "result": result}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(path), json.dumps(record, indent=1, default=str) + "\n")
