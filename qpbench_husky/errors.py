"""One exception hierarchy with a single base class.

The CLI turns :class:`InputError` (and its subclasses) into a one-line message and exit status 2;
any other :class:`QpbenchError` is a bug or an environment problem and is reported the same way
with exit status 1.

Layer: base.
"""

from __future__ import annotations

__all__ = ["QpbenchError", "InputError", "DatasetError", "SchemaVersionError", "SolverError", "MalformedAnswerError",
           "ImageTooLargeError",
           "OutputError"]


class QpbenchError(Exception):
    """Base class of every error this package raises on purpose."""


class InputError(QpbenchError):
    """Bad user input: unknown scenario or solver, bad number, unwritable path (CLI exit 2)."""


class DatasetError(InputError):
    """A dataset or results file is unreadable, truncated, corrupt or not ours."""


class SchemaVersionError(DatasetError):
    """A file carries a schema version this code cannot read."""


class SolverError(QpbenchError):
    """A solver could not be called (not installed, bad settings)."""


class MalformedAnswerError(SolverError):
    """A solver returned something that is not an answer (not a ``qpsolvers.Solution``, or arrays that
    are not vectors of numbers of the problem's sizes): the solve is ``failed``, never a crash."""


class ImageTooLargeError(SolverError):
    """A target image's code or data does not fit the emulated machine's memory (the linker says so,
    e.g. OSQP's generated workspace at a long horizon): the cells that need that image are failed
    rows naming it, the rest of the run goes on."""


class OutputError(QpbenchError):
    """Writing an output failed in mid-run (disk full, folder removed or made read-only): CLI exit 1.
    Everything finished before the failure is kept, so rerunning the same command resumes."""
