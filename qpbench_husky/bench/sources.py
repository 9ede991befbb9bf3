"""Where replayed instances come from: our datasets, or foreign ``qpsolvers.Problem.save`` archives.

A DATASET argument is either a dataset directory or chunk file (read with
:func:`qpbench_husky.log.reader.open_dataset`), or a ``.npz`` file or a directory of ``.npz`` files
(each a ``qpsolvers.Problem.save`` archive, e.g. the foreign mpc_qpbenchmark set). Foreign files
become one run named after their directory, stepped in the order of the number in their file name
(``LIPMWALK12.npz`` is step 12), with no input layout (so no |delta u_0| and no shifted warm start).

Layer: bench.
"""

from __future__ import annotations

import re
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import Any

from ..errors import DatasetError

__all__ = ["ReplayInstance", "load_instances", "is_npz_source"]

_TRAILING_NUMBER = re.compile(r"(\d+)$")


@dataclass(frozen=True)
class ReplayInstance:
    """One instance to replay: ``problem`` (qpsolvers.Problem), ``meta`` (dict, see CONTRACTS.md),
    ``instance_id`` (unique within its dataset)."""

    problem: Any
    meta: dict[str, Any]
    instance_id: str


def is_npz_source(path: Path) -> bool:
    """True for a ``.npz`` file, or a directory holding ``.npz`` files and no dataset metadata."""
    if path.is_file():
        return path.suffix == ".npz"
    return path.is_dir() and not (path / "_dataset.json").exists() and any(path.glob("*.npz"))


def _npz_step(path: Path) -> tuple[int, str]:
    match = _TRAILING_NUMBER.search(path.stem)
    return (int(match.group(1)) if match else -1, path.stem)


def _load_npz(path: Path) -> Iterator[ReplayInstance]:
    import qpsolvers

    files = [path] if path.is_file() else sorted(path.glob("*.npz"), key=_npz_step)
    run_id = path.stem if path.is_file() else path.name
    for index, f in enumerate(files):
        try:
            problem = qpsolvers.Problem.load(str(f))
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            raise DatasetError(f"{f}: not a qpsolvers problem archive ({exc})") from None
        step, stem = _npz_step(f)
        meta = {"run_id": run_id, "scenario": "foreign", "formulation": None, "horizon": None,
                "step_index": step if step >= 0 else index, "t_s": None, "contact_mask": None,
                "source_name": f.name}
        yield ReplayInstance(problem=problem, meta=meta, instance_id=stem)


def load_instances(path: str | Path, limit: int | None = None) -> tuple[str, list[ReplayInstance]]:
    """(dataset label, instances) for one DATASET argument, the first ``limit`` only if given;
    DatasetError if unreadable.

    The label is the resolved path: it is part of every result's key, so a rerun resumes only
    when it names the same files.
    """
    p = Path(path)
    if not p.exists():
        raise DatasetError(f"{p}: no such file or directory")
    label = str(p.resolve())
    if is_npz_source(p):
        return label, list(islice(_load_npz(p), limit))
    from ..log.reader import open_dataset

    dataset = open_dataset(p)
    instances = [ReplayInstance(problem=i.problem, meta=dict(i.meta), instance_id=i.instance_id)
                 for i in islice(dataset.iter_instances(), limit)]
    return label, instances
