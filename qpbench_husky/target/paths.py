"""The replay paths ``target:NAME`` and ``target:NAME-float32`` (registered by prefix in
``bench/paths.py``).

Layer: target. The parent checks the name and the tools (:func:`check_path`) and builds every
image the run needs (:func:`prepare`) before a worker starts; in the worker process each cell is
one QP solved by the firmware in a long-lived :class:`~.session.EmulatorSession`, one session per
(path, solver) and run: a new run (replay chunk) boots a fresh one, so the count of every QP
depends only on the QPs of its own run before it, however runs are spread over workers. Counts are
exact, so each QP runs once (no timed repeats); the row's runtime columns stay empty and the
``target_*`` columns hold what the target spent. The answer goes through the same KKT check and
|du0| against the float64 reference as every other path.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from typing import Any

from ..bench.protocol import SolveReply, SolveRequest
from ..bench.warmstart import layout_from_meta
from ..errors import ImageTooLargeError, InputError
from ..vocabulary import target_path_parts
from .build import TARGET_SOLVERS, Image, built_image
from .table import Target, get_target

log = logging.getLogger(__name__)

__all__ = ["check_path", "supported_solvers", "prepare", "solve_request", "path_target", "reply_columns",
           "BOOT_BUDGET_S"]

#: Seconds allowed for building an image in a worker (a Dask worker without the cache) and booting.
BOOT_BUDGET_S = 300.0


def path_target(path: str) -> tuple[Target, str]:
    """(target, precision) of a target path; :class:`InputError` for an unknown target or a board."""
    parts = target_path_parts(path)
    if parts is None or not parts[0]:
        raise InputError(f"--paths: {path!r} is not a target path (target:NAME or target:NAME-float32)")
    target = get_target(parts[0], option="--paths")
    from .importer import import_mode

    if not target.emulated and import_mode() is None:
        raise InputError(f"--paths: target {target.name} is a board: build its firmware with `qpbench-husky target "
                         "build`, run it there and turn its log into rows with `qpbench-husky target import`")
    return target, parts[1]


def check_path(path: str) -> None:
    """The path names an emulated target whose tools are here (one-line InputError otherwise)."""
    from .importer import import_mode
    from .toolchain import require

    target, _ = path_target(path)
    if import_mode() is None:
        require(target)


def supported_solvers(path: str, solvers: Sequence[str]) -> tuple[str, ...]:
    """The solvers among ``solvers`` with a target build."""
    return tuple(s for s in solvers if s in TARGET_SOLVERS)


def prepare(path: str, config: Any, shapes: Sequence[tuple[str, int]]) -> None:
    """Build (cached) every image the run needs, in the parent, before any worker starts."""
    from .importer import import_mode

    target, precision = path_target(path)
    if import_mode() is not None:
        return  # answers come from a log; images are built (for their footprint) when tools allow
    if "daqp" in config.solvers:
        from ..codegen.daqp_source import daqp_sources

        daqp_sources()  # InputError naming the fetch step when absent
    for solver in supported_solvers(path, config.solvers):
        if solver == "osqp":
            for formulation, horizon in shapes:
                if formulation in ("dense", "sparse") and horizon >= 1:
                    try:
                        built_image(solver, target, precision, formulation, horizon)
                    except ImageTooLargeError as exc:  # a measured limit: that shape's cells are failed rows
                        log.warning("%s: its cells on %s are failed rows", exc, path)
        else:
            built_image(solver, target, precision)


def reply_columns(reply: Any, image: Image, target: Target) -> dict[str, Any]:
    """The ``target_*`` result columns (and ``allocates_after_setup``) of one
    :class:`~.session.TargetReply` (or an imported board line, same attributes)."""
    fp = image.meta["footprint"]
    doubles = image.meta.get("double_precision_code")
    return {
        "target_precision": image.precision, "target_clock_hz": target.clock_hz,
        "target_instructions": reply.instructions, "target_cycles_low": reply.cycles_low,
        "target_cycles_high": reply.cycles_high, "target_time_low_s": reply.time_low_s,
        "target_time_high_s": reply.time_high_s,
        "target_instruction_mix": json.dumps(reply.mix, sort_keys=True) if reply.mix else None,
        "target_iterations": reply.iterations, "target_systick_instructions": reply.systick_instructions,
        "target_code_bytes": fp["solver_code_bytes"], "target_const_bytes": fp["solver_const_bytes"],
        "target_static_ram_bytes": fp["solver_static_ram_bytes"], "target_heap_peak_bytes": reply.heap_peak_bytes,
        "target_stack_peak_bytes": reply.stack_peak_bytes, "target_qp_data_bytes": reply.qp_data_bytes,
        "target_double_routines": (bool(doubles) if image.precision == "float32" else None),
        "target_setup_instructions": getattr(reply, "setup_instructions", None),
        "target_setup_cycles_low": getattr(reply, "setup_cycles_low", None),
        "target_setup_cycles_high": getattr(reply, "setup_cycles_high", None),
        "target_flash_bytes": fp.get("solver_flash_bytes"),
        "allocates_after_setup": (None if reply.setup or reply.heap_calls is None else reply.heap_calls > 0),
    }


def _session_for(req: SolveRequest, layout: Any, chains: dict[str, Any], send: Callable[[object], None]) -> Any:
    from ..codegen.runtime import c_tolerances
    from .session import EmulatorSession

    target, precision = path_target(req.path)
    slot = f"{req.path}|{req.solver}|{req.profile}"
    chain = req.chain or req.solver
    current = chains.get(slot)
    if current is not None and current[0] == chain:
        return current[1], current[2], target
    if current is not None:
        current[1].close()  # a new run: a fresh boot
        chains.pop(slot, None)
    send(("setup-started", BOOT_BUDGET_S))
    image = built_image(req.solver, target, precision, layout.formulation, layout.horizon)
    session = EmulatorSession(image, target, settings=c_tolerances(req.solver, precision, req.profile))
    session.start()
    send(("setup-done",))
    chains[slot] = (chain, session, image)
    return session, image, target


def _imported(req: SolveRequest, layout: Any, chains: dict[str, Any], where: tuple[Any, Any]) -> SolveReply:
    """A cell answered from a firmware log (import mode, see :mod:`.importer`)."""
    from .frames import encode_qp
    from .importer import read_board_log

    target, precision = path_target(req.path)
    if "_import" not in chains:
        board = read_board_log(*where)
        try:
            image: Image | None = built_image(req.solver, target, precision,
                                              layout.formulation if layout else None, layout.horizon if layout else None)
        except (InputError, OSError):
            image = None  # no tools here: footprint columns stay empty
        chains["_import"] = (board, image)
    board, image = chains["_import"]
    instance_id = (req.instance_key or "").split("|", 1)[-1]
    if instance_id not in board.by_instance:
        return SolveReply(exception=f"instance {instance_id} has no result line in the log")
    logged, counter = board.by_instance[instance_id]
    encoded = encode_qp(req.solver, req.problem, layout, board.real_bytes)
    logged.x, logged.y, logged.z, logged.z_box = encoded.decode(logged.x, logged.y, logged.z)
    logged.qp_data_bytes = len(encoded.payload)
    if board.counter == "cycles" and counter is not None:
        logged.cycles_low = logged.cycles_high = float(counter)
        logged.time_low_s = logged.time_high_s = counter / target.clock_hz
    elif board.counter == "ticks" and counter is not None and target.instructions_per_tick:
        logged.systick_instructions = int(round(counter * target.instructions_per_tick))
    from ..codegen.runtime import STATUS_TEXT

    logged.status_text = STATUS_TEXT.get(req.solver, {}).get(logged.status, f"status {logged.status}")
    columns = reply_columns(logged, image, target) if image is not None else {"target_precision": precision}
    return SolveReply(answer=logged.answer(), native_setup=logged.setup, columns=columns)


def solve_request(req: SolveRequest, chains: dict[str, Any], send: Callable[[object], None]) -> SolveReply:
    """Answer one cell of a target path (worker side)."""
    from .importer import import_mode

    if req.solver not in TARGET_SOLVERS:
        return SolveReply(exception=f"no target build for {req.solver!r}")
    layout = layout_from_meta(req.meta or {})
    where = import_mode()
    if where is not None:
        return _imported(req, layout, chains, where)
    if req.solver == "osqp" and layout is None:
        return SolveReply(exception="target path: instance meta does not give the MPC layout (OSQP needs it)")
    try:
        session, image, target = _session_for(req, layout, chains, send)
    except Exception as exc:  # noqa: BLE001 - a build or boot failure is this cell's outcome
        return SolveReply(exception=f"{type(exc).__name__}: {exc}"[:300])
    send(("deadline", session.deadline_s + 5.0))
    reply = session.solve(req.problem, layout)
    if reply.outcome is not None:
        return SolveReply(exception=reply.error, outcome=reply.outcome, first_call_s=reply.host_s)
    columns = reply_columns(reply, image, target)
    return SolveReply(answer=reply.answer(), exception=reply.error, first_call_s=reply.host_s,
                      native_setup=reply.setup, columns=columns)
