"""Where replayed instances come from: our datasets, or foreign ``qpsolvers.Problem.save`` archives.

A DATASET argument is either a dataset directory or chunk file (read with
:func:`qpbench_husky.log.reader.open_dataset`), or a ``.npz`` file or a directory of ``.npz`` files
(each a ``qpsolvers.Problem.save`` archive, e.g. the foreign mpc_qpbenchmark set). Foreign files
become one run named after their directory, stepped in the order of the number in their file name
(``LIPMWALK12.npz`` is step 12), with no input layout (so no |delta u_0| and no shifted warm start);
they are read by the ``import`` command's loader (:func:`qpbench_husky.log.interop.load_npz_problem`),
so a file that is not a problem archive becomes one ``invalid-input`` instance, not a refusal of all.

Layer: bench.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from itertools import islice
from pathlib import Path
from typing import Any

from ..errors import DatasetError

__all__ = ["ReplayInstance", "Source", "load_source", "is_npz_source"]

log = logging.getLogger(__name__)

_TRAILING_NUMBER = re.compile(r"(\d+)$")


@dataclass(frozen=True)
class ReplayInstance:
    """One instance to replay: ``problem`` (qpsolvers.Problem, None if it could not be read),
    ``meta`` (dict, see CONTRACTS.md), ``instance_id`` (unique within its dataset). ``invalid``
    says why it cannot be trusted before any check of the problem itself (undecodable row, chunk
    failing its checksum, unreadable file): such an instance gives ``invalid-input`` rows."""

    problem: Any
    meta: dict[str, Any]
    instance_id: str
    invalid: tuple[str, ...] = ()


@dataclass
class Source:
    """One DATASET argument, loaded: ``label`` (part of every result's key), the instances, how many
    the dataset holds (before ``limit``), whether its writer closed it (False: killed or still
    running), and one message per chunk that could not be read at all (its instances are missing)."""

    label: str
    instances: list[ReplayInstance]
    n_instances: int
    complete: bool
    errors: list[str] = field(default_factory=list)


def is_npz_source(path: Path) -> bool:
    """True for a ``.npz`` file, or a directory holding ``.npz`` files and no dataset metadata."""
    if path.is_file():
        return path.suffix == ".npz"
    return path.is_dir() and not (path / "_dataset.json").exists() and any(path.glob("*.npz"))


def _npz_step(path: Path) -> tuple[int, str]:
    match = _TRAILING_NUMBER.search(path.stem)
    return (int(match.group(1)) if match else -1, path.stem)


def _load_npz(path: Path) -> Iterator[ReplayInstance]:
    from ..log.interop import load_npz_problem

    files = [path] if path.is_file() else sorted(path.glob("*.npz"), key=_npz_step)
    run_id = path.stem if path.is_file() else path.name
    for index, f in enumerate(files):
        step, stem = _npz_step(f)
        meta = {"run_id": run_id, "scenario": "foreign", "formulation": None, "horizon": None,
                "step_index": step if step >= 0 else index, "t_s": None, "contact_mask": None,
                "source_name": f.name}
        try:
            # The import command's loader: nothing is unpickled, and a bad file is one bad instance.
            yield ReplayInstance(problem=load_npz_problem(f), meta=meta, instance_id=stem)
        except DatasetError as exc:
            yield ReplayInstance(problem=None, meta=meta, instance_id=stem, invalid=(str(exc),))


def _load_dataset(p: Path, label: str, limit: int | None, every: int = 1) -> Source:
    from ..log.reader import (
        ChunkChecksumError,
        DuplicateInstanceError,
        RowDecodeError,
        UnreadableChunkError,
        open_dataset,
    )

    dataset = open_dataset(p)
    dataset.check_not_empty()
    source = Source(label, [], len(dataset), dataset.complete)
    for k, item in enumerate(dataset.iter_checked(verify=True)):
        if limit is not None and len(source.instances) >= limit:
            break
        if k % every:
            continue
        if isinstance(item, ChunkChecksumError):
            log.warning("%s", item)  # its instances follow, each marked invalid
        elif isinstance(item, DuplicateInstanceError):
            # Its own row, under a name saying what it is: the first instance of that id keeps its key.
            source.instances.append(ReplayInstance(
                problem=None, meta=dict(item.meta or {}), instance_id=f"{item.instance_id} (duplicate {item.occurrence})",
                invalid=(f"instance id {item.instance_id} occurs more than once in the dataset",)))
        elif isinstance(item, RowDecodeError):
            source.instances.append(ReplayInstance(problem=None, meta=dict(item.meta or {}),
                                                   instance_id=item.instance_id, invalid=(item.reason,)))
        elif isinstance(item, UnreadableChunkError):
            # One row in place of the instances the chunk held (their ids cannot be read).
            log.warning("%s", item)
            source.instances.append(ReplayInstance(problem=None, meta={}, instance_id=item.label,
                                                   invalid=(str(item),)))
        elif isinstance(item, DatasetError):
            source.errors.append(str(item))
        else:
            invalid = () if item.integrity_error is None else (item.integrity_error,)
            source.instances.append(ReplayInstance(problem=item.problem, meta=dict(item.meta),
                                                   instance_id=item.instance_id, invalid=invalid))
    return source


def load_source(path: str | Path, limit: int | None = None, every: int = 1) -> Source:
    """One DATASET argument: every ``every``-th item (instance or bad row, in the dataset's order,
    the first included), the first ``limit`` of those only if given; ``DatasetError`` if it
    cannot be opened at all or holds no instance. Undecodable rows and rows of a chunk failing its
    checksum become invalid instances; the rest is loaded.

    The label is the resolved path: it is part of every result's key, so a rerun resumes only
    when it names the same files.
    """
    p = Path(path)
    if not p.exists():
        raise DatasetError(f"{p}: no such file or directory")
    label = str(p.resolve())
    if is_npz_source(p):
        instances = list(islice(islice(_load_npz(p), 0, None, every), limit))
        return Source(label, instances, len(instances), True)
    return _load_dataset(p, label, limit, every)
