"""Results of firmware run elsewhere (a board, or a transcript of an emulator session): the lines
it printed turned into replay rows, through the replay itself.

Layer: target. ``qpbench-husky target export`` writes the frames a board reads (its input file)
and a sidecar JSON naming the dataset, the instances in order, the solver, target and precision;
the board's firmware prints one ``QPT1 r`` line per frame (``c/qpt_main.c``). ``target import
LOG --frames SIDECAR`` replays those instances on the path ``target:NAME[-float32]`` in *import
mode* (:data:`IMPORT_ENV` names the log and the sidecar, so worker processes see them): each cell
takes its answer from the log instead of an emulator, and gets the same KKT check, |du0| and
columns as an emulated cell. A board's DWT cycle count fills ``target_cycles_low`` = ``high``
(measured, not modelled); an emulator's SysTick count fills ``target_systick_instructions``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..atomic import atomic_write, atomic_write_text
from ..errors import InputError
from .frames import parse_line
from .session import TargetReply

__all__ = ["IMPORT_ENV", "BoardLog", "read_board_log", "write_frames", "frames_sidecar", "emulate_frames_file", "import_mode"]

#: Environment variable of import mode: "LOG" + os.pathsep + "SIDECAR".
IMPORT_ENV = "QPBENCH_HUSKY_TARGET_IMPORT"


@dataclass
class BoardLog:
    """A parsed log: the hello line's ``solver``, ``real_bytes``, ``counter`` kind, and by instance
    id (through the sidecar's order) the reply (x, y, z still in the solver's layout) and its counter."""

    solver: str
    real_bytes: int
    counter: str
    sidecar: dict[str, Any]
    by_instance: dict[str, tuple[TargetReply, int | None]]


def write_frames(frames: list[bytes], instance_ids: list[str], out: Path, sidecar: dict[str, Any]) -> Path:
    """Write the frames file ``out`` (what the board reads) and ``out``.json (the sidecar), each
    atomically, the sidecar last (a sidecar names a complete frames file)."""
    side = frames_sidecar(out)
    atomic_write(out, lambda tmp: tmp.write_bytes(b"".join(frames)))
    atomic_write_text(side, json.dumps({**sidecar, "instances": instance_ids}, indent=1))
    return side


def frames_sidecar(frames: Path) -> Path:
    """The sidecar ``FRAMES.json`` of a frames file (what `target import` reads beside it)."""
    return frames.with_name(frames.name + ".json")


def read_board_log(log_path: Path, sidecar_path: Path) -> BoardLog:
    """Parse a firmware log against its sidecar; :class:`InputError` (one line) when the log has no
    hello line, a malformed line, or more results than frames."""
    try:
        sidecar = json.loads(Path(sidecar_path).read_text())
        lines = Path(log_path).read_text(errors="replace").splitlines()
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"target import: cannot read {log_path} / {sidecar_path} ({exc})") from None
    ids = list(sidecar.get("instances", []))
    hello = None
    out: dict[str, tuple[TargetReply, int | None]] = {}
    for number, text in enumerate(lines, 1):
        start = text.find("QPT1 ")
        if start < 0:
            continue  # a debugger's own output around the firmware's
        line = parse_line(text[start:], hello.int("real") if hello is not None else None)
        if line.kind == "hello":
            hello = line
            continue
        if line.kind != "r":
            continue
        if hello is None:
            raise InputError(f"{log_path}:{number}: a result line before the firmware's hello line")
        seq = line.int("seq") or 0
        if not 1 <= seq <= len(ids):
            raise InputError(f"{log_path}:{number}: seq {seq} is not one of the {len(ids)} exported frames")
        assert line.x is not None and line.y is not None and line.z is not None
        out[ids[seq - 1]] = (TargetReply(
            seq=seq, status=line.int("status"), solved=line.int("solved") == 1, iterations=line.int("iter"),
            x=line.x, y=line.y, z=line.z, heap_peak_bytes=line.int("heap"), stack_peak_bytes=line.int("stack"),
            heap_calls=line.int("allocs"), setup=not out), line.int("counter"))
    if hello is None:
        raise InputError(f"{log_path}: no firmware hello line (QPT1 hello ...): not a firmware log")
    return BoardLog(solver=hello.fields.get("solver", ""), real_bytes=int(hello.int("real") or 8),
                    counter=hello.fields.get("counter", "none"), sidecar=sidecar, by_instance=out)


def import_mode() -> tuple[Path, Path] | None:
    """(log, sidecar) when import mode is on in this process."""
    value = os.environ.get(IMPORT_ENV)
    if not value or os.pathsep not in value:
        return None
    log_path, sidecar = value.split(os.pathsep, 1)
    return Path(log_path), Path(sidecar)


def emulate_frames_file(image: Any, target: Any, frames: Path, log_path: Path, timeout_s: float = 600.0) -> int:
    """Run ``image`` on an emulated Cortex-M ``target`` the way a board runs it under a debugger:
    the firmware reads the frames *file* through semihosting and writes its lines to ``log_path``
    (no plugin: the counter column is SysTick's). Returns QEMU's exit status (0: every frame read)."""
    import subprocess

    from .toolchain import tool_path

    if target.kind != "qemu-system":
        raise InputError(f"target {target.name}: emulating a frames file needs a qemu-system target (a Cortex-M)")
    for p in (frames, log_path):
        if " " in str(p.resolve()):
            raise InputError(f"{p}: semihosting arguments cannot contain spaces")
    log_path.write_text("")
    cmd = [tool_path(target.qemu), "-M", target.machine, "-cpu", target.cpu, "-display", "none", "-monitor", "none",
           "-serial", "null", "-nodefaults", "-icount", "shift=0,align=off", "-semihosting-config",
           f"enable=on,target=native,arg=image,arg={frames.resolve()},arg={log_path.resolve()}",
           "-kernel", str(image.elf)]
    try:
        return subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, timeout=timeout_s, check=False).returncode
    except subprocess.TimeoutExpired:
        raise InputError(f"emulating {frames} took longer than {timeout_s:.0f} s") from None
