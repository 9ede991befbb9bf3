"""The output policy of every command that writes (layer: base, like :mod:`~qpbench_husky.atomic`).

Every file a command writes follows five rules (docs/CONTRACTS.md, "Output policy"):

1. **Checked before any work.** An output directory exists and takes a file (tried by creating and
   removing one: as root, permission bits say yes to read-only mounts and ``/proc``), or can be
   created under one that does; it is not an instance dataset nor inside one. A single output file
   is absent or a regular file (never a link, a folder, a FIFO or a device). Nothing is created by
   the check.
2. **Never follow a symbolic link out of the output directory.** A link found where a file or a
   folder is to be written is refused; with ``force`` a link where a *file* goes is replaced by the
   file (the rename replaces the link itself, so nothing is written where it points).
3. **Never replace a file the command did not write.** The directory's record
   (:data:`RECORD_NAME`, a hidden JSON file) holds the SHA-256 of every file a qpbench-husky command
   wrote there; an existing file is replaced only if the record has it and it is unchanged since.
   Anything else is refused in one line (exit 2) unless ``force``.
4. **Fresh temporary names, then a rename.** Files are written into a hidden staging folder inside
   the output directory (a whole new directory, e.g. an imported dataset, beside it) and renamed
   into place once every one of them is complete.
5. **Nothing left behind on refusal or failure.** The staging folder and every directory the
   command created are removed. A SIGKILL can leave only a hidden staging folder, never a partial
   file under a final name.

:class:`OutputDir` applies rules 1-5 to files written into one directory; :func:`new_directory`
to a directory built whole; :func:`check_output_dir` and :func:`check_output_file` are rule 1 for
outputs written incrementally (instance logs, results files), which never replace anything.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from types import TracebackType

from .atomic import UMASK, atomic_write_text
from .errors import InputError

__all__ = ["OutputDir", "new_directory", "check_output_dir", "check_output_file", "is_dataset_dir", "file_sha256",
           "special_file",
           "RECORD_NAME", "DATASET_MARKER", "STAGING_PREFIX"]

#: The record of the files qpbench-husky commands wrote into a directory (rule 3).
RECORD_NAME = ".qpbench-husky-outputs.json"
#: The file that makes a directory an instance dataset (``log.format.DATASET_META_FILE``).
DATASET_MARKER = "_dataset.json"
#: Prefix of the hidden staging folders (rule 4).
STAGING_PREFIX = ".qpbench-staging-"
_RECORD_FORMAT = "qpbench-husky/outputs"
_FORCE_HINT = "--force replaces it"


def is_dataset_dir(path: Path) -> bool:
    """True if ``path`` is an instance dataset directory (holds :data:`DATASET_MARKER`)."""
    return os.path.lexists(Path(path) / DATASET_MARKER)


def _writable_reason(directory: Path) -> str | None:
    """None if a file can be created in ``directory``, else why not."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".qpbench-write-probe.", dir=directory)
    except OSError as exc:
        return exc.strerror or str(exc)
    os.close(fd)
    os.unlink(probe)
    return None


def check_output_dir(directory: str | Path, what: str, *, empty: bool = False) -> Path:
    """Rule 1 for a directory that files will be written into; :class:`InputError` naming ``what``
    (e.g. ``"--out out/report"``) otherwise. ``empty``: it must also be absent or empty (one
    dataset per directory). Creates nothing; returns ``directory`` as a Path."""
    directory = Path(directory)
    if os.path.lexists(directory):
        if not directory.is_dir():  # a link the user named to a folder is that folder
            raise InputError(f"{what}: exists and is not a directory")
        if empty and any(directory.iterdir()):
            raise InputError(f"{what}: exists and is not empty (one dataset per directory)")
        existing = directory
    else:
        existing = directory.absolute().parent
        while not existing.exists():
            if existing.is_symlink():
                raise InputError(f"{what}: {existing} is a broken symbolic link")
            existing = existing.parent
        if not existing.is_dir():
            raise InputError(f"{what}: cannot be created ({existing} is not a directory)")
    for folder in (existing.absolute(), *existing.absolute().parents):
        if is_dataset_dir(folder):
            raise InputError(f"{what}: {folder} is an instance dataset; write outputs elsewhere")
    reason = _writable_reason(existing)
    if reason is not None:
        where = f"{existing} is not writable" if existing == directory else f"cannot be created in {existing}"
        raise InputError(f"{what}: {where} ({reason})")
    return directory


def _kind(mode: int) -> str:
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "a file"


def special_file(path: str | Path) -> str | None:
    """What ``path`` is if it exists and is not a regular file once links are followed ("a FIFO",
    "a device", "a directory", "a symbolic link loop", ...), else None. Readers check it before
    opening: a FIFO would block them, a device never end."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return None if not os.path.islink(path) else "a broken symbolic link"
    except OSError as exc:
        return "a symbolic link loop" if exc.errno == errno.ELOOP else f"unreadable ({exc.strerror or exc})"
    return None if stat.S_ISREG(mode) else _kind(mode)


def check_output_file(path: str | Path, what: str) -> Path:
    """Rule 1 for one output file written in place by its own format's rules (a results file, a
    lock): its directory passes :func:`check_output_dir` and ``path`` is absent or a regular file.
    :class:`InputError` naming ``what`` otherwise; returns ``path`` as a Path."""
    path = Path(path)
    check_output_dir(path.absolute().parent, f"{what} {path}")
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return path
    if not stat.S_ISREG(mode):
        raise InputError(f"{what}: {path} is {_kind(mode)}; expected a file (qpbench-husky never writes "
                         "through links or into special files)")
    return path


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class OutputDir:
    """Files written into the directory ``root`` under the output policy (see the module docstring).

    ``what`` names the output in errors (``"--out out/report"``); ``force`` lets files the command
    did not write (and links where a file goes) be replaced. Use as a context manager: write with
    :meth:`write` (into the staging folder), then :meth:`commit`; an exception, or leaving the block
    without committing, discards everything. :meth:`check` refuses conflicts before any work::

        with OutputDir(out, "--out " + str(out)) as target:
            target.check(["report.md"])
            target.write("report.md", text)
            target.commit()
    """

    def __init__(self, root: str | Path, what: str, *, force: bool = False) -> None:
        self.root = check_output_dir(root, what)
        self.what = what
        self.force = force
        self._staging: Path | None = None
        self._created: list[Path] = []  # directories this object made, outermost first

    # -- rule 1-3: checks -------------------------------------------------------------------------

    def _record(self) -> dict[str, set[str]]:
        """File name -> the SHA-256 digests a qpbench-husky command wrote under that name."""
        path = self.root / RECORD_NAME
        try:
            if not stat.S_ISREG(os.lstat(path).st_mode):
                return {}
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}  # no record, or an unreadable one: no file here counts as ours
        files = data.get("files") if isinstance(data, dict) else None
        if not isinstance(files, dict):
            return {}
        return {str(k): {str(h) for h in (v if isinstance(v, list) else [v])} for k, v in files.items()}

    def _conflict(self, name: str, record: dict[str, set[str]]) -> str | None:
        """Why writing ``name`` (a relative POSIX path) would break rules 2-3, or None."""
        target = self.root
        parts = Path(name).parts
        for i, part in enumerate(parts):
            target = target / part
            try:
                mode = os.lstat(target).st_mode
            except FileNotFoundError:
                return None  # the rest of the path is new
            last = i == len(parts) - 1
            if not last:
                if not stat.S_ISDIR(mode):  # a link here would take the write elsewhere, even with force
                    return f"{target} is {_kind(mode)}, where a directory of the output goes"
                continue
            if stat.S_ISDIR(mode):
                return f"{target} is a directory, where a file of the output goes"
            if self.force:
                return None
            if stat.S_ISREG(mode) and file_sha256(target) in record.get(name, set()):
                return None  # written by a qpbench-husky command and unchanged since
            if not stat.S_ISREG(mode):
                return f"{target} is {_kind(mode)}; {_FORCE_HINT} (never what it points to)"
            return f"{target} exists and was not written by qpbench-husky (or was changed since); {_FORCE_HINT}"
        return None

    def check(self, names: Iterable[str] = (), directories: Iterable[str] = ()) -> None:
        """Refuse now (:class:`InputError`, one line) if writing ``names`` (files) or using
        ``directories`` (folders the command creates or reuses, e.g. a build folder) would break
        the policy. Creates nothing."""
        record = self._record()
        for name in names:
            why = self._conflict(name, record)
            if why is not None:
                raise InputError(f"{self.what}: {why}")
        for name in directories:
            path = self.root / name
            try:
                mode = os.lstat(path).st_mode
            except FileNotFoundError:
                continue
            if not stat.S_ISDIR(mode):
                raise InputError(f"{self.what}: {path} is {_kind(mode)}, where a directory of the output goes")

    # -- rule 4: staging ----------------------------------------------------------------------------

    @property
    def staging(self) -> Path:
        """The hidden folder files are written into before :meth:`commit` (created on first use,
        with ``root`` if that does not exist yet)."""
        if self._staging is None:
            missing = []
            folder = self.root.absolute()
            while not folder.exists():
                missing.append(folder)
                folder = folder.parent
            for folder in reversed(missing):
                folder.mkdir()
                self._created.append(folder)
            self._staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=self.root))
            os.chmod(self._staging, 0o777 & ~UMASK)
        return self._staging

    def write(self, name: str, data: bytes | str | Callable[[Path], object]) -> Path:
        """Stage the file ``name`` (relative POSIX path): its bytes, text (UTF-8), or a callable
        that writes the file at the path it is given. Returns the staged path."""
        path = self.staging / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, bytes):
            path.write_bytes(data)
        elif isinstance(data, str):
            path.write_text(data, encoding="utf-8")
        else:
            data(path)
        return path

    def staged_names(self) -> list[str]:
        """Every file staged so far, as relative POSIX paths, sorted."""
        if self._staging is None:
            return []
        return sorted(p.relative_to(self._staging).as_posix() for p in self._staging.rglob("*")
                      if p.is_file() and not p.is_symlink())

    def commit(self) -> list[Path]:
        """Check every staged file against the policy, then rename each into place; returns the
        final paths. :class:`InputError` (and nothing written) on a conflict."""
        names = self.staged_names()
        assert self._staging is not None or not names
        record = self._record()
        for name in names:
            why = self._conflict(name, record)
            if why is not None:
                raise InputError(f"{self.what}: {why}")
        staged = {name: file_sha256(self.staging / name) for name in names}
        # Record old and new digests first: a kill between two renames leaves only files the
        # record knows, so the rerun may replace them.
        self._write_record({**record, **{n: record.get(n, set()) | {h} for n, h in staged.items()}})
        paths = []
        for name in names:
            target = self.root / name
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(self.staging / name, target)
            paths.append(target)
        self._write_record({**record, **{n: {h} for n, h in staged.items()}})
        self._remove_staging()
        self._created = []  # the directories now hold the output: keep them
        return paths

    def _write_record(self, files: dict[str, set[str]]) -> None:
        body = {"format": _RECORD_FORMAT, "version": 1, "files": {k: sorted(v) for k, v in sorted(files.items())}}
        atomic_write_text(self.root / RECORD_NAME, json.dumps(body, indent=1), fsync=False)

    def _remove_staging(self) -> None:
        if self._staging is not None:
            shutil.rmtree(self._staging, ignore_errors=True)
            self._staging = None

    def discard(self) -> None:
        """Drop everything staged and every directory this object created (rule 5)."""
        self._remove_staging()
        for folder in reversed(self._created):
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if empty: never anything another process put there
        self._created = []

    def __enter__(self) -> OutputDir:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.discard()  # after a commit there is nothing left to discard


class new_directory:  # noqa: N801 - used as a context manager, like open()
    """Build a whole new directory (e.g. an imported dataset): ``path`` must be absent or an empty
    directory. ``with new_directory(path, what) as staging:`` yields a hidden staging directory
    beside ``path``, renamed to ``path`` when the block ends without an exception (and without
    :meth:`cancel`); else it is removed with every folder this created (rule 5)."""

    def __init__(self, path: str | Path, what: str) -> None:
        self.path = Path(path)
        if self.path.is_symlink():  # renamed over, a link would be replaced, not what it points to
            raise InputError(f"{what}: is a symbolic link; give the directory itself")
        check_output_dir(self.path, what, empty=True)
        self._created: list[Path] = []
        self._cancelled = False
        self.staging: Path | None = None

    def cancel(self) -> None:
        """Discard the staging directory at the end of the block instead of renaming it."""
        self._cancelled = True

    def __enter__(self) -> Path:
        parent = self.path.absolute().parent
        while not parent.exists():
            self._created.append(parent)
            parent = parent.parent
        for folder in reversed(self._created):
            folder.mkdir()
        self.staging = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{self.path.name}-",
                                             dir=self.path.absolute().parent))
        os.chmod(self.staging, 0o777 & ~UMASK)
        return self.staging

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        assert self.staging is not None
        if exc_type is None and not self._cancelled:
            try:
                os.rename(self.staging, self.path)  # replaces an empty directory; refuses a non-empty one
                return
            except OSError:
                self._discard()
                raise
        self._discard()

    def _discard(self) -> None:
        assert self.staging is not None
        shutil.rmtree(self.staging, ignore_errors=True)
        for folder in self._created:  # innermost first
            with contextlib.suppress(OSError):
                folder.rmdir()
