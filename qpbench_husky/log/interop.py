"""Exchange with other tools: qpsolvers' ``.npz`` files and qpbenchmark test sets.

- qpsolvers-npz: one ``<name>.npz`` per problem with keys P, q, G, h, A, b, lb, ub, as written by
  ``qpsolvers.Problem.save``: dense arrays, an absent one stored as a 0-d object array holding
  None (which ``np.load(allow_pickle=False)`` refuses and ``Problem.load`` maps back to None).
- qpbenchmark: a Parquet file in qpbenchmark's ``ProblemList`` layout (row-major flattened
  dense P, G, A; vectors; ``name``) plus a small test-set module next to it, so that
  ``qpbenchmark DIR/<set_name>.py run`` benchmarks the instances.

Layer: log. Exports follow the output policy (:mod:`qpbench_husky.output`): all or nothing, never a
partial file, never a file replaced that qpbench-husky did not write (unless ``force``).
"""

from __future__ import annotations

import io
import re
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import qpsolvers
import scipy.sparse as spa

from ..errors import DatasetError, InputError, OutputError
from ..output import OutputDir, new_directory, special_file
from .format import MATRIX_NAMES
from .reader import Instance
from .validate import MAX_VARIABLES
from .writer import InstanceLogger

__all__ = ["export_npz", "export_qpbenchmark", "load_npz_problem", "import_npz_dir", "list_npz_files", "ImportReport",
           "safe_file_stem", "qpbenchmark_class_name", "NPZ_KEYS", "MAX_NPZ_BYTES"]

NPZ_KEYS: tuple[str, ...] = ("P", "q", "G", "h", "A", "b", "lb", "ub")
#: Largest total size of a problem's arrays once expanded (80 MB: ten million float64 entries, e.g. a
#: dense 2000 x 2000 P with 1500 dense constraint rows); larger archives are refused unread.
MAX_NPZ_BYTES = 80_000_000
_SET_NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")


def safe_file_stem(name: str) -> str:
    """``name`` with every character outside ``[A-Za-z0-9_.-]`` replaced by '_' (file-name safe)."""
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", name).lstrip(".")
    return stem or "_"


def _dense(matrix: np.ndarray | spa.spmatrix | None) -> np.ndarray | None:
    if matrix is None:
        return None
    if isinstance(matrix, spa.spmatrix | spa.sparray):  # spa.issparse, in a form mypy narrows
        return matrix.toarray()
    return np.asarray(matrix, dtype=np.float64)


# -- qpsolvers npz ------------------------------------------------------------------------------

def _npz_bytes(problem: qpsolvers.Problem) -> bytes:
    arrays = {key: _dense(getattr(problem, key)) if key in MATRIX_NAMES else getattr(problem, key)
              for key in NPZ_KEYS}
    buffer = io.BytesIO()
    # np.array(None) is the 0-d object array qpsolvers writes for an absent matrix or vector.
    entries: dict[str, Any] = {key: np.array(None) if value is None else np.asarray(value)
                               for key, value in arrays.items()}  # (keys are NPZ_KEYS, never savez's options)
    np.savez(buffer, **entries)
    return buffer.getvalue()


def export_npz(instances: Iterable[Instance], out_dir: str | Path, *, force: bool = False) -> list[Path]:
    """Write each instance as ``out_dir/<instance_id>.npz``; returns the paths.

    All or nothing, under the output policy (:class:`~qpbench_husky.output.OutputDir`): the files are
    staged and moved into place only once every instance is written, so an error raised by
    ``instances`` (e.g. an invalid instance refused) or by the file system leaves no file behind, and
    a file of the same name that qpbench-husky did not write is refused unless ``force``. Sparse
    matrices are densified (the npz format is dense); values stay bit-exact. ``OutputError`` if
    writing fails."""
    with OutputDir(out_dir, f"export DIR {out_dir}", force=force) as target:
        try:
            used: set[str] = set()
            for instance in instances:
                stem = safe_file_stem(instance.instance_id)
                if stem in used:
                    raise DatasetError(f"two instances map to the file name {stem}.npz")
                used.add(stem)
                target.write(f"{stem}.npz", _npz_bytes(instance.problem))
            return sorted(target.commit())
        except OSError as exc:
            raise OutputError(f"{out_dir}: cannot write ({exc.strerror or exc}); no file exported") from None


def load_npz_problem(path: str | Path) -> qpsolvers.Problem:
    """Read a qpsolvers-npz file without unpickling anything.

    Missing keys and 0-d None entries are absent (None). Integer or float32 arrays are converted
    to float64. ``DatasetError`` naming the file if it is not a regular file (a FIFO, a device, a
    directory, a link loop), not a readable npz of a problem, or larger than the bounds: at most
    :data:`MAX_NPZ_BYTES` of arrays once expanded (checked from the archive's directory before
    anything is read) and :data:`~qpbench_husky.log.validate.MAX_VARIABLES` variables.
    """
    path = Path(path)
    _check_regular_file(path)
    _check_archive_signature(path)
    _check_expanded_size(path)
    try:
        archive = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise DatasetError(f"{path}: not a readable .npz file ({str(exc).splitlines()[0] or type(exc).__name__})") \
            from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise DatasetError(f"{path}: a single .npy array, not an .npz problem")
    values: dict[str, np.ndarray | None] = {}
    with archive:
        for key in NPZ_KEYS:
            if key not in archive.files:
                values[key] = None
                continue
            try:
                value = archive[key]
            except ValueError:  # object array (qpsolvers' 0-d None) refused without pickle
                values[key] = None
                continue
            except (OSError, zipfile.BadZipFile, EOFError) as exc:
                raise DatasetError(f"{path}: entry {key} is corrupt ({exc})") from None
            if not (np.issubdtype(value.dtype, np.number) or value.dtype == np.bool_):
                raise DatasetError(f"{path}: entry {key} has non-numeric dtype {value.dtype}")
            values[key] = value.astype(np.float64, copy=False)
    if values["P"] is None or values["q"] is None:
        raise DatasetError(f"{path}: no P or q: not a qpsolvers problem file")
    n = max(values["q"].size, *values["P"].shape[:2]) if values["P"].ndim else values["q"].size
    if n > MAX_VARIABLES:
        raise DatasetError(f"{path}: {n} variables, above the {MAX_VARIABLES} this harness accepts "
                           "(its convexity check is a dense eigenvalue test)")
    for key in ("q", "h", "b", "lb", "ub"):
        vector = values[key]
        if vector is not None and vector.ndim != 1:
            values[key] = vector.ravel()
    return qpsolvers.Problem(**values)


def _check_regular_file(path: Path) -> None:
    """``DatasetError`` unless ``path`` is (or links to) a regular file: opening a FIFO would block,
    a device would never end."""
    kind = special_file(path)
    if kind is None:
        return
    if kind.startswith("a symbolic link loop") or kind.startswith("unreadable"):
        raise DatasetError(f"{path}: unreadable ({kind})")
    raise DatasetError(f"{path}: not a problem file: it is {kind}")


def _check_expanded_size(path: Path) -> None:
    """``DatasetError`` if the archive's arrays would expand beyond :data:`MAX_NPZ_BYTES` (read from
    the zip directory: a 1 MB file of zeros can hold a 1 GB matrix)."""
    try:
        with zipfile.ZipFile(path) as archive:
            size = sum(info.file_size for info in archive.infolist()
                       if info.filename.removesuffix(".npy") in NPZ_KEYS)
    except (OSError, zipfile.BadZipFile, EOFError, ValueError):
        return  # not a zip (a bare .npy, or damage): np.load says what it is
    if size > MAX_NPZ_BYTES:
        raise DatasetError(f"{path}: its arrays expand to {size / 1e6:.0f} MB, above the "
                           f"{MAX_NPZ_BYTES / 1e6:.0f} MB this harness reads per problem")


def _check_archive_signature(path: Path) -> None:
    """``DatasetError`` saying what the file is if it is neither a zip archive (.npz) nor a .npy."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(64)
    except OSError as exc:
        raise DatasetError(f"{path}: unreadable ({exc.strerror or exc})") from None
    if head.startswith((b"PK\x03\x04", b"PK\x05\x06", b"\x93NUMPY")):
        return
    if not head:
        raise DatasetError(f"{path}: not a readable .npz file (the file is empty)")
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not a readable .npz file (no zip signature)") from None
    if text.isprintable() or all(c.isprintable() or c.isspace() for c in text):
        first = text.strip().splitlines()[0][:30] if text.strip() else ""
        raise DatasetError(f"{path}: not a readable .npz file: it is a text file (starting {first!r})")
    raise DatasetError(f"{path}: not a readable .npz file (no zip signature)")


@dataclass
class ImportReport:
    """What :func:`import_npz_dir` did. ``errors`` holds one line per file it could not read (not
    imported); ``invalid`` the imported problems that fail
    :func:`~qpbench_husky.log.validate.validate_problem`, with why (the replay records them as
    ``invalid-input``)."""

    out: Path
    imported: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    invalid: list[tuple[str, list[str]]] = field(default_factory=list)
    #: False when no file could be read: no dataset is created
    written: bool = True


def _natural_key(path: Path) -> list[int | str]:
    # LIPMWALK2 before LIPMWALK10: compare digit runs as numbers.
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def list_npz_files(src_dir: str | Path) -> list[Path]:
    """Every entry named ``*.npz`` of a directory, in natural order (LIPMWALK2 before LIPMWALK10):
    also those that are not regular files (a FIFO, a link to a device, a folder), which
    :func:`load_npz_problem` then refuses one line each."""
    src = Path(src_dir)
    if not src.is_dir():
        raise InputError(f"{src}: not a directory")
    return sorted((p for p in src.iterdir() if p.suffix == ".npz"), key=_natural_key)


def import_npz_dir(src_dir: str | Path, out: str | Path, *, scenario: str | None = None,
                   chunk_instances: int = 100, on_file: Callable[[Path], None] | None = None,
                   on_invalid: Callable[[str, list[str]], None] | None = None) -> ImportReport:
    """Turn every ``*.npz`` in ``src_dir`` (natural sort order) into a dataset at ``out``.

    Instances get ``instance_id`` = ``source_name`` = the file stem, ``step_index`` stays null
    (they are not from a run of ours), and ``scenario`` the given label. Unreadable files are
    skipped and listed in ``ImportReport.errors``; the readable ones are kept. Each problem is
    validated as it is imported: an invalid one (non-symmetric or non-PSD P, NaN entries, mismatched
    dimensions...) is imported as it is and listed in ``ImportReport.invalid``, and ``on_invalid``
    is called with its name and defects. ``on_file`` is called after each file (progress bars).
    The dataset is built aside and renamed to ``out`` at the end (:class:`~qpbench_husky.output.
    new_directory`: ``out`` must be absent or empty); an error, or no readable file, leaves nothing.
    """
    from .validate import validate_problem

    src = Path(src_dir)
    files = list_npz_files(src)
    if not files:
        raise InputError(f"{src}: no .npz files")
    report = ImportReport(Path(out))
    meta = {"source": "import", "source_dir": str(src.resolve()), "scenario": scenario}
    target = new_directory(out, f"--out {out}")
    with target as staging, InstanceLogger(staging, meta, chunk_instances=chunk_instances, max_chunk_sim_s=None,
                                           warm_up=False) as logger:
        for path in files:
            if on_file is not None:
                on_file(path)
            try:
                problem = load_npz_problem(path)
                # The scenario label is a per-row column too, so the scenario filter works on imports.
                logger.append(problem, instance_id=path.stem, source_name=path.stem,
                              labels=None if scenario is None else {"scenario": scenario})
            except (DatasetError, InputError) as exc:
                report.errors.append(str(exc))
                continue
            report.imported.append(path.stem)
            defects = validate_problem(problem)
            if defects:
                report.invalid.append((path.stem, defects))
                if on_invalid is not None:
                    on_invalid(path.stem, defects)
        if not report.imported:
            target.cancel()  # no dataset of nothing: the refusals say why
            report.written = False
    return report


# -- qpbenchmark --------------------------------------------------------------------------------

def qpbenchmark_class_name(set_name: str) -> str:
    """The class name qpbenchmark's loader looks for in ``<set_name>.py``."""
    return set_name.title().replace("_", "")


_TEST_SET_TEMPLATE = '''"""qpbenchmark test set of {count} QP instances exported by qpbench-husky.

Run: qpbenchmark {set_name}.py run   (the problems are in {set_name}.parquet next to this file)
"""

from pathlib import Path

from qpbenchmark import ParquetTestSet


class {class_name}(ParquetTestSet):
    """QP instances logged from the Husky-beta centroidal MPC (or imported into its format)."""

    @property
    def description(self) -> str:
        return {description!r}

    @property
    def title(self) -> str:
        return {title!r}

    @property
    def sparse_only(self) -> bool:
        return False

    def __init__(self):
        super().__init__(Path(__file__).with_name("{set_name}.parquet"))
'''

_QPBENCHMARK_SCHEMA = pa.schema([(key, pa.list_(pa.float64())) for key in NPZ_KEYS] + [("name", pa.string())])


def export_qpbenchmark(instances: Iterable[Instance], out_dir: str | Path, set_name: str = "husky_mpc_qps",
                       *, description: str = "", row_group_instances: int = 100,
                       force: bool = False) -> tuple[Path, Path, int]:
    """Write ``out_dir/<set_name>.parquet`` and ``out_dir/<set_name>.py``; returns both paths and
    the number of problems. ``set_name`` must be a lowercase identifier (qpbenchmark derives
    the class name from it). Matrices are densified, as qpbenchmark's Parquet layout is dense.
    All or nothing under the output policy, as :func:`export_npz`."""
    if not _SET_NAME_RE.match(set_name):
        raise InputError(f"test-set name {set_name!r} must be a lowercase identifier such as husky_mpc_qps")
    names = (f"{set_name}.parquet", f"{set_name}.py")
    count = 0

    def write(tmp: Path) -> None:
        nonlocal count
        with pq.ParquetWriter(tmp, _QPBENCHMARK_SCHEMA, compression="zstd") as writer:
            rows: dict[str, list] = {key: [] for key in _QPBENCHMARK_SCHEMA.names}
            for instance in instances:
                problem = instance.problem
                for key in NPZ_KEYS:
                    value = getattr(problem, key)
                    value = _dense(value) if key in MATRIX_NAMES else value
                    rows[key].append(None if value is None else np.asarray(value, dtype=np.float64).ravel())
                rows["name"].append(instance.instance_id)
                count += 1
                if len(rows["name"]) >= row_group_instances:
                    writer.write_table(pa.table(rows, schema=_QPBENCHMARK_SCHEMA))
                    rows = {key: [] for key in _QPBENCHMARK_SCHEMA.names}
            if rows["name"] or count == 0:
                writer.write_table(pa.table(rows, schema=_QPBENCHMARK_SCHEMA))

    with OutputDir(out_dir, f"export DIR {out_dir}", force=force) as target:
        target.check(names)  # before any instance is read
        try:
            # An error raised by ``instances`` (an invalid instance refused) discards the staged file:
            # nothing is left.
            target.write(names[0], write)
            text = _TEST_SET_TEMPLATE.format(
                count=count, set_name=set_name, class_name=qpbenchmark_class_name(set_name),
                description=description or f"{count} QP instances exported by qpbench-husky",
                title=f"qpbench-husky {set_name}")
            target.write(names[1], text)
            target.commit()
            parquet_path, py_path = (target.root / name for name in names)
        except OSError as exc:
            raise OutputError(f"{out_dir}: cannot write ({exc.strerror or exc})") from None
    return parquet_path, py_path, count

