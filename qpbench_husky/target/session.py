"""A long-lived emulator session: one QEMU process running one firmware image, fed one QP after
another from the host, answering each with the solution and what the target spent on it.

Layer: target. Start a session once per (solver, target, precision) image and keep it for a whole
run (a replay chunk, a closed-loop walk): booting costs ~0.1 s, a QP then costs its emulation plus
well under a millisecond of host work (encoding, a pipe write, one line parsed).

Channels, all FIFOs in a private temporary folder: frames go to the firmware's input (semihosting
``SYS_READ`` on Cortex-M, ``read`` in user mode), the firmware writes one text line per QP to its
output, and our plugin writes one binary record per QP (exact instruction count and class mix
between the markers, and up to the driver's phase mark) to a third. A QEMU that dies (a fault: the
firmware exits with status 70; a solve that used the whole stack, 71) or
does not answer within the QP's deadline is reported as ``crashed`` / ``timeout`` and restarted at
the next call; a QP that ran past the instruction budget is reported as ``timeout`` with its count.

Not thread-safe; use it from one thread. QEMU is killed when the thread that started the session
exits (``PR_SET_PDEATHSIG``), and by :meth:`EmulatorSession.close` (also at interpreter exit).
"""

from __future__ import annotations

import atexit
import ctypes
import logging
import os
import select
import shutil
import signal
import struct
import subprocess
import tempfile
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..answer import Answer
from ..errors import SolverError
from .build import Image, plugin_library
from .frames import EncodedQP, config_frame, encode_qp, parse_line, quit_frame
from .table import CPI_KEYS, DEFAULT_INSTRUCTION_BUDGET, Target
from .toolchain import require, tool_path

__all__ = ["EmulatorSession", "TargetReply", "DEFAULT_INSTRUCTION_BUDGET", "MIN_INSTRUCTIONS_PER_S"]

log = logging.getLogger(__name__)

#: Slowest emulation rate assumed when turning the budget into a wall-time deadline (instructions/s).
MIN_INSTRUCTIONS_PER_S = 5e6
#: Seconds a session may take to boot and say hello.
BOOT_TIMEOUT_S = 30.0
#: A plugin record: magic, then (instructions, counts of CPI_KEYS) to the end marker and to the phase mark.
_BLOCK = 1 + len(CPI_KEYS)
_RECORD = struct.Struct(f"<{1 + 2 * _BLOCK}Q")
_RECORD_MAGIC = 0x3154504351
_PR_SET_PDEATHSIG = 1


@dataclass
class TargetReply:
    """What one QP cost on the target, and its answer.

    ``outcome`` is None for a QP the firmware answered, else ``crashed`` or ``timeout`` (``error``
    says why). ``x``, ``y``, ``z``, ``z_box``: the solution and multipliers in qpsolvers'
    convention (float64 arrays of the logged problem's sizes; None where the solver gives none).
    ``instructions``: exact count between the markers around the solver call (plugin, calibration
    subtracted); ``mix``: count per class of :data:`~.table.CPI_KEYS`; ``cycles_low``/``high``
    and ``time_low_s``/``high_s``: the target's cycle model applied to the mix, and at its part's
    clock. ``systick_instructions``: SysTick ticks times instructions per tick (emulated Cortex-M
    with icount; None elsewhere), a cross-check of ``instructions`` to one tick. ``heap_peak_bytes``:
    most live heap bytes during the QP; ``stack_peak_bytes``: stack used below the solve call;
    ``heap_calls``: malloc/free calls during the QP; ``setup``: first QP since boot (its heap calls
    are set-up). ``setup_instructions`` and ``setup_cycles_low``/``high``: the part of the count
    up to the driver's phase mark (its set-up: DAQP's LDP transformation of H and A, OSQP's data
    update and refactorisation, QOCO's set-up or update); the rest is the solve. ``host_s``: wall
    time of the call here.
    """

    seq: int
    outcome: str | None = None
    error: str | None = None
    status: int | None = None
    status_text: str = ""
    solved: bool = False
    iterations: int | None = None
    x: np.ndarray | None = None
    y: np.ndarray | None = None
    z: np.ndarray | None = None
    z_box: np.ndarray | None = None
    instructions: int | None = None
    mix: dict[str, int] = field(default_factory=dict)
    cycles_low: float | None = None
    cycles_high: float | None = None
    time_low_s: float | None = None
    time_high_s: float | None = None
    systick_instructions: int | None = None
    heap_peak_bytes: int | None = None
    stack_peak_bytes: int | None = None
    heap_calls: int | None = None
    setup: bool = False
    setup_instructions: int | None = None
    setup_cycles_low: float | None = None
    setup_cycles_high: float | None = None
    qp_data_bytes: int = 0
    host_s: float = 0.0

    def answer(self) -> Answer:
        """The reply as the package's answer type (no problem attached)."""
        found = self.outcome is None and self.solved and self.x is not None and bool(np.all(np.isfinite(self.x)))
        return Answer(problem=None, found=found, x=self.x, y=self.y, z=self.z, z_box=self.z_box,
                      status=self.status_text or (self.outcome or ""), iterations=self.iterations or 0,
                      update_kind="setup" if self.setup else "matrices")


def _die_with_parent() -> None:  # pragma: no cover - runs in the forked child
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


_LIVE: weakref.WeakSet[EmulatorSession] = weakref.WeakSet()


def _close_all() -> None:
    for session in list(_LIVE):
        session.close()


atexit.register(_close_all)


class EmulatorSession:
    """One QEMU process running ``image`` for ``target`` (see the module docstring).

    Parameters
    ----------
    image, target
        The built firmware (:func:`~.build.built_image`) and its target row.
    icount : bool
        Run QEMU with ``-icount shift=0`` (system emulation only): the virtual clock follows the
        instruction count, so SysTick cross-checks the plugin. About as fast either way here.
    instruction_budget : int or None
        Instructions one QP may take (its answer is a ``timeout`` beyond); None: the target's.
    settings : (eps_abs, eps_rel, max_iter, apply) or None
        Solver settings sent once after boot (None: the solver's defaults).
    transcript : path or None
        Append every line the firmware prints to this file (the format a board prints, which
        ``qpbench-husky target import`` reads).
    """

    def __init__(self, image: Image, target: Target, *, icount: bool = True,
                 instruction_budget: int | None = None,
                 settings: tuple[float, float, int, bool] | None = None,
                 transcript: str | Path | None = None) -> None:
        if not target.emulated:
            raise SolverError(f"target {target.name} is a board: run its firmware there and import the log")
        require(target)
        self.image = image
        self.target = target
        self.icount = icount and target.kind == "qemu-system"
        self.instruction_budget = int(target.instruction_budget if instruction_budget is None else instruction_budget)
        self.settings = settings
        self.transcript = None if transcript is None else Path(transcript)
        self.real_bytes = int(image.meta["real_bytes"])
        self.boots = 0
        self._proc: subprocess.Popen[bytes] | None = None
        self._dir: Path | None = None
        self._fds: dict[str, int] = {}
        self._buffer = b""
        self._seq = 0
        self._answered_since_boot = 0
        self._calibration = np.zeros(2 * _BLOCK, dtype=np.int64)
        self._stderr: Any = None
        _LIVE.add(self)

    # lifecycle --------------------------------------------------------------------------------
    @property
    def pid(self) -> int | None:
        """QEMU's process id while it runs."""
        return self._proc.pid if self._proc is not None and self._proc.poll() is None else None

    @property
    def deadline_s(self) -> float:
        """Wall-time bound of one QP, from the instruction budget (seconds)."""
        return 2.0 + self.instruction_budget / MIN_INSTRUCTIONS_PER_S

    def _command(self, fifo_in: Path, fifo_out: Path, fifo_plugin: Path) -> list[str]:
        meta = self.image.meta
        plugin = (f"{plugin_library()},begin={meta['mark_begin']:#x},end={meta['mark_end']:#x},"
                  f"phase={meta['mark_phase']:#x},isa={self.target.isa},out={fifo_plugin}")
        qemu = tool_path(self.target.qemu or "")
        if self.target.kind == "qemu-user":
            return [qemu, "-plugin", plugin, str(self.image.elf), str(fifo_in), str(fifo_out)]
        cmd = [qemu, "-M", self.target.machine or "", "-cpu", self.target.cpu or "", "-display", "none",
               "-monitor", "none", "-serial", "null", "-nodefaults",
               "-semihosting-config", f"enable=on,target=native,arg=image,arg={fifo_in},arg={fifo_out}",
               "-kernel", str(self.image.elf), "-plugin", plugin]
        if self.icount:
            cmd += ["-icount", "shift=0,align=off"]
        return cmd

    def start(self) -> None:
        """Boot QEMU (done by the first :meth:`solve` when not called)."""
        if self.pid is not None:
            return
        self._stop()
        self._dir = Path(tempfile.mkdtemp(prefix="qpbench-target-"))
        paths = {name: self._dir / f"{name}.fifo" for name in ("in", "out", "plugin")}
        for p in paths.values():
            os.mkfifo(p, 0o600)
        # O_RDWR never blocks on a FIFO; non-blocking I/O below is bounded by deadlines.
        self._fds = {name: os.open(p, os.O_RDWR | os.O_NONBLOCK) for name, p in paths.items()}
        try:
            import fcntl

            fcntl.fcntl(self._fds["in"], 1031, 1 << 20)  # F_SETPIPE_SZ: a whole frame fits the pipe
        except OSError:
            log.debug("could not enlarge the frame pipe")
        self._stderr = tempfile.TemporaryFile(prefix="qpbench-qemu-")
        self._proc = subprocess.Popen(self._command(paths["in"], paths["out"], paths["plugin"]),
                                      stdin=subprocess.DEVNULL, stdout=self._stderr, stderr=self._stderr,
                                      preexec_fn=_die_with_parent, close_fds=True)
        self.boots += 1
        self._buffer = b""
        self._answered_since_boot = 0
        deadline = time.monotonic() + BOOT_TIMEOUT_S
        hello = self._read_line(deadline)
        if hello is None:
            error = self._failure_text("did not boot")
            self._stop()
            raise SolverError(f"{self.target.name} firmware ({self.image.solver}): {error}")
        record = self._read_record(deadline)
        if record is None:
            error = self._failure_text("sent no calibration record")
            self._stop()
            raise SolverError(f"{self.target.name} firmware ({self.image.solver}): {error}")
        self._calibration = record
        if self.settings is not None:
            eps_abs, eps_rel, max_iter, has_eps = self.settings
            # seq 0: solve frames keep the numbers 1, 2, ... of an exported frames file
            self._write(config_frame(eps_abs, eps_rel, max_iter, has_eps, self.real_bytes, 0), deadline)
            if self._read_line(deadline) is None:
                error = self._failure_text("did not take its settings")
                self._stop()
                raise SolverError(f"{self.target.name} firmware ({self.image.solver}): {error}")

    def _failure_text(self, what: str) -> str:
        proc = self._proc
        code = None if proc is None else proc.poll()
        tail = ""
        if self._stderr is not None:
            self._stderr.seek(0)
            lines = [ln for ln in self._stderr.read().decode(errors="replace").splitlines() if ln.strip()]
            tail = lines[-1][:200] if lines else ""
        if code == 70:
            return "the firmware faulted (hard, memory, bus or usage fault)"
        if code == 71:
            return "the solve used the firmware's whole stack (its peak is unknown)"
        state = "still running" if code is None else f"QEMU exited with status {code}"
        return f"{what} ({state}{': ' + tail if tail else ''})"

    def _stop(self) -> None:
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.kill()
            self._proc.wait()
            self._proc = None
        for fd in self._fds.values():
            os.close(fd)
        self._fds = {}
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None

    def close(self) -> None:
        """Stop the firmware (a quit frame, then QEMU is ended) and remove the FIFOs."""
        if self.pid is not None:
            try:
                self._write(quit_frame(0), time.monotonic() + 1.0)
                self._proc.wait(timeout=1.0)  # type: ignore[union-attr]
            except (OSError, subprocess.TimeoutExpired, TimeoutError):
                log.debug("firmware did not stop by itself; killing QEMU")
        self._stop()

    def __enter__(self) -> EmulatorSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # I/O --------------------------------------------------------------------------------------
    def _alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def _write(self, data: bytes, deadline: float) -> None:
        view = memoryview(data)
        fd = self._fds["in"]
        while view:
            try:
                n = os.write(fd, view)
                view = view[n:]
                continue
            except BlockingIOError:
                pass
            if not self._alive():
                raise BrokenPipeError("QEMU exited")
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("frame not taken in time")
            select.select([], [fd], [], min(left, 0.05))

    def _read_some(self, channel: str, limit: int, deadline: float) -> bytes | None:
        """Up to ``limit`` bytes of ``channel`` once it has any (b"" on a spurious wake-up), None when
        QEMU died or the deadline passed."""
        fd = self._fds[channel]
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        ready, _, _ = select.select([fd], [], [], min(left, 0.05))
        if not ready:
            return None if not self._alive() else b""
        try:
            return os.read(fd, limit)
        except BlockingIOError:
            return b""

    def _read_line(self, deadline: float) -> str | None:
        """The next output line, or None when QEMU died or the deadline passed."""
        while b"\n" not in self._buffer:
            data = self._read_some("out", 1 << 20, deadline)
            if data is None:
                return None
            self._buffer += data
        line, _, self._buffer = self._buffer.partition(b"\n")
        text = line.decode(errors="replace")
        if self.transcript is not None:
            with open(self.transcript, "a") as fh:
                fh.write(text + "\n")
        return text

    def _read_record(self, deadline: float) -> np.ndarray | None:
        """The plugin's next record as [instructions, class counts..., the same up to the phase mark],
        None on death or deadline."""
        data = b""
        while len(data) < _RECORD.size:
            more = self._read_some("plugin", _RECORD.size - len(data), deadline)
            if more is None:
                return None
            data += more
        words = _RECORD.unpack(data)
        if words[0] != _RECORD_MAGIC:
            raise SolverError("counting plugin: record out of step")
        return np.array(words[1:], dtype=np.int64)

    # solving ----------------------------------------------------------------------------------
    def encode(self, problem: Any, layout: Any = None) -> EncodedQP:
        """``problem`` in this image's solver form (see :func:`~.frames.encode_qp`)."""
        return encode_qp(self.image.solver, problem, layout, self.real_bytes)

    def solve(self, problem: Any, layout: Any = None) -> TargetReply:
        """Solve one ``qpsolvers.Problem`` on the target (``layout``: the MPC decision layout, which
        OSQP's fixed structure needs). Boots QEMU when it is not running."""
        started = time.perf_counter()
        try:
            encoded = self.encode(problem, layout)
        except ValueError as exc:
            self._seq += 1
            return TargetReply(seq=self._seq, outcome=None, error=f"cannot encode the QP: {exc}",
                               status_text="not encodable", host_s=time.perf_counter() - started)
        reply = self.solve_encoded(encoded)
        reply.host_s = time.perf_counter() - started
        return reply

    def solve_encoded(self, encoded: EncodedQP) -> TargetReply:
        """Solve an already encoded QP (see :meth:`solve`)."""
        started = time.perf_counter()
        self.start()
        self._seq += 1
        seq = self._seq
        deadline = time.monotonic() + self.deadline_s
        try:
            self._write(encoded.frame(seq), deadline)
        except (BrokenPipeError, TimeoutError) as exc:
            return self._lost(seq, isinstance(exc, TimeoutError), "frame not delivered")
        line = self._read_line(deadline)
        if line is None:
            return self._lost(seq, self._alive(), "no answer")
        parsed = parse_line(line, self.real_bytes)
        if parsed.kind == "error":
            if parsed.fields.get("what") != "too-large":  # the firmware refuses those before the markers
                self._read_record(deadline)  # the markers ran around the failed call too
            return TargetReply(seq=seq, error=f"firmware: {parsed.fields.get('what', 'error')}",
                               status_text=f"firmware error {parsed.fields.get('what', '')}".strip(),
                               host_s=time.perf_counter() - started)
        record = self._read_record(deadline)
        if record is None:
            return self._lost(seq, self._alive(), "no instruction count")
        return self._reply(seq, parsed, record, encoded, time.perf_counter() - started)

    def _lost(self, seq: int, timed_out: bool, what: str) -> TargetReply:
        outcome = "timeout" if timed_out else "crashed"
        error = (f"no answer within {self.deadline_s:.0f} s (instruction budget {self.instruction_budget:,})"
                 if timed_out else self._failure_text(what))
        self._stop()
        return TargetReply(seq=seq, outcome=outcome, error=error, status_text=outcome)

    def _reply(self, seq: int, parsed: Any, record: np.ndarray, encoded: EncodedQP, host_s: float) -> TargetReply:
        counts = record - self._calibration
        instructions = int(counts[0])
        mix = {k: int(v) for k, v in zip(CPI_KEYS, counts[1:_BLOCK])}
        low, high = self.target.cycles(mix)
        setup_low, setup_high = self.target.cycles(dict(zip(CPI_KEYS, (int(v) for v in counts[_BLOCK + 1:]))))
        x, y, z, z_box = encoded.decode(parsed.x, parsed.y, parsed.z)
        status = parsed.int("status")
        from ..codegen.runtime import STATUS_TEXT

        text = STATUS_TEXT.get(self.image.solver, {}).get(status, f"status {status}") if status is not None else ""
        ticks = parsed.int("counter")
        per_tick = self.target.instructions_per_tick
        setup = self._answered_since_boot == 0
        self._answered_since_boot += 1
        reply = TargetReply(
            seq=seq, status=status, status_text=text, solved=parsed.int("solved") == 1,
            iterations=parsed.int("iter"), x=x, y=y, z=z, z_box=z_box, instructions=instructions, mix=mix,
            cycles_low=low, cycles_high=high, time_low_s=low / self.target.clock_hz,
            time_high_s=high / self.target.clock_hz,
            systick_instructions=(int(round(ticks * per_tick)) if self.icount and ticks is not None and per_tick
                                  else None),
            heap_peak_bytes=parsed.int("heap"), stack_peak_bytes=parsed.int("stack"),
            heap_calls=parsed.int("allocs"), setup=setup, qp_data_bytes=len(encoded.payload), host_s=host_s,
            setup_instructions=int(counts[_BLOCK]), setup_cycles_low=setup_low, setup_cycles_high=setup_high)
        if instructions > self.instruction_budget:
            reply.outcome = "timeout"
            reply.error = f"{instructions:,} instructions, past the budget of {self.instruction_budget:,}"
        return reply
