"""Names of the benchmark's axes: formulations, modes, solve paths, missed-deadline policies (layer: base).

Every command, results file and campaign spells them this way; check user input with
:func:`check_choice` (and formulations, which carry a block size, with :func:`check_formulation`).
"""

from __future__ import annotations

from collections.abc import Iterable

from .errors import InputError

__all__ = ["FORMULATIONS", "MODES", "PATHS", "ON_MISS", "TARGET_PATH_PREFIX", "target_path_parts", "check_choice",
           "PARTIAL_PREFIX", "check_formulation", "is_formulation", "block_size"]

#: How the MPC is written as a QP: states eliminated (``dense``) or kept as variables (``sparse``).
FORMULATIONS: tuple[str, ...] = ("dense", "sparse")
#: Partial condensing: ``partial:B`` condenses the horizon in blocks of B steps, keeping each block's
#: end state as a variable (:mod:`qpbench_husky.controller.partial_qp`): B = 1 is the sparse QP, B = H
#: the dense one.
PARTIAL_PREFIX = "partial:"
#: ``cold``: each QP solved from scratch; ``warm``: started from the previous step's answer.
MODES: tuple[str, ...] = ("cold", "warm")
#: How a solver is called: through ``qpsolvers.solve_problem``, through its own stateful API
#: (``native``), through CVXPY, or as generated C code (float64 / float32).
PATHS: tuple[str, ...] = ("qpsolvers", "native", "cvxpy", "codegen", "codegen-float32")
#: What the closed loop does with an answer past its deadline (:mod:`qpbench_husky.controller.delay`).
ON_MISS: tuple[str, ...] = ("hold", "late")
#: Paths on an embedded target: ``target:NAME`` runs the C solver in float64 on target NAME (a row
#: of the targets table, ``qpbench_husky/target/targets.toml``), ``target:NAME-float32`` in float32,
#: as ``codegen`` / ``codegen-float32`` on the host.
TARGET_PATH_PREFIX = "target:"


def target_path_parts(path: str) -> tuple[str, str] | None:
    """(target name, precision) of a ``target:`` path, None for any other path name."""
    if not path.startswith(TARGET_PATH_PREFIX):
        return None
    name = path[len(TARGET_PATH_PREFIX):]
    if name.endswith("-float32"):
        return name[:-len("-float32")], "float32"
    return name, "float64"


def check_choice(option: str, what: str, values: Iterable[str], known: tuple[str, ...]) -> tuple[str, ...]:
    """``values`` as a tuple without duplicates, each one of ``known``.

    Parameters
    ----------
    option : str
        Where the values come from, for the message (e.g. ``"--paths"``).
    what : str
        What one value is, for the message (e.g. ``"path"``).
    values : iterable of str
        The values to check.
    known : tuple of str
        The accepted values, e.g. :data:`PATHS`.

    Returns
    -------
    tuple of str
        The values, in order, duplicates removed.

    Raises
    ------
    InputError
        Naming the first unknown value and the accepted ones.
    """
    out = tuple(dict.fromkeys(values))
    for value in out:
        if value not in known:
            raise InputError(f"{option}: unknown {what} {value!r} (choose from {', '.join(known)})")
    return out


def _partial_block(value: str) -> int | None:
    """B of a ``partial:B`` name whose B is a decimal integer spelled without leading zeros (one
    spelling per formulation: results group by the name), else None."""
    if not value.startswith(PARTIAL_PREFIX):
        return None
    digits = value[len(PARTIAL_PREFIX):]
    if not (digits.isascii() and digits.isdigit()) or str(int(digits)) != digits:
        return None
    return int(digits)


def check_formulation(value: object, horizon: int | None = None, option: str = "--formulation") -> str:
    """``value`` if it names a formulation: ``dense``, ``sparse`` or ``partial:B`` with B an integer
    from 1 to ``horizon`` (any B >= 1 when the horizon is not given); the one check of every
    formulation a user names.

    Raises
    ------
    InputError
        One line naming ``option``, the value and what is accepted.
    """
    if not isinstance(value, str):
        raise InputError(f"{option}: a formulation is a name, got {value!r}")
    if value in FORMULATIONS:
        return value
    if not value.startswith(PARTIAL_PREFIX):
        raise InputError(f"{option}: unknown formulation {value!r} (known: {', '.join(FORMULATIONS)}, "
                         f"{PARTIAL_PREFIX}B)")
    block = _partial_block(value)
    top = "the horizon" if horizon is None else f"the horizon {horizon}"
    if block is None or block < 1 or (horizon is not None and block > horizon):
        raise InputError(f"{option}: {value!r}: the block size B of {PARTIAL_PREFIX}B must be an integer from 1 to "
                         f"{top} (steps condensed into one block)")
    return value


def is_formulation(value: object) -> bool:
    """Whether ``value`` is spelled as a formulation (``partial:B`` with any integer B >= 1): what a
    reader of results or logs accepts without knowing the horizon."""
    block = _partial_block(value) if isinstance(value, str) else None
    return value in FORMULATIONS or (block is not None and block >= 1)


def block_size(formulation: str, horizon: int) -> int:
    """Horizon steps condensed into one block: H for ``dense``, 1 for ``sparse``, B for ``partial:B``
    (:func:`check_formulation` first: a name it refuses raises ``ValueError`` here)."""
    if formulation == "dense":
        return int(horizon)
    if formulation == "sparse":
        return 1
    block = _partial_block(formulation)
    if block is None or block < 1:
        raise ValueError(f"not a formulation: {formulation!r}")
    return block
