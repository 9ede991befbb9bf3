"""Footprint of a firmware image from its GNU ld link map, and the check that a float32 build runs
no double-precision code.

Layer: target. Input sections are attributed to the object that brought them: ``obj/solver/``
(the solver's sources), ``obj/driver/`` (our driver of it), ``obj/firmware/`` (the replay loop and
platform layer) or the libraries (newlib / glibc, libm, libgcc). Kinds: code (``.text``, vectors,
unwind tables), constant data (``.rodata``), initialised data (``.data``: RAM, plus its copy in
flash), zeroed data (``.bss``); the frame buffer ``.qpt_io`` (the QP the host sends, which a
controller would hold anyway) is reported apart.
"""

from __future__ import annotations

import re
import subprocess
from collections import defaultdict
from pathlib import Path
from typing import Any

from .table import Target
from .toolchain import tool_path

__all__ = ["map_footprint", "double_precision_code", "DOUBLE_ROUTINE"]

_INPUT = re.compile(r"^ (\S+)\s+0x([0-9a-fA-F]+)\s+0x([0-9a-fA-F]+)\s+(\S.*)$")
_WRAPPED = re.compile(r"^\s+0x([0-9a-fA-F]+)\s+0x([0-9a-fA-F]+)\s+(\S.*)$")
_SKIP = (".debug", ".comment", ".ARM.attributes", ".note", ".gnu", ".stab", "*fill*", ".igot", ".iplt", ".rela")
#: Names of double-precision routines: the EABI soft-float helpers and libgcc's, and libm's double
#: functions a float32 build must not call.
DOUBLE_ROUTINE = re.compile(
    r"^(__aeabi_(d[a-z0-9]+|[a-z0-9]+2d)|__(add|sub|mul|div|neg|extendsf|truncdf|fix|fixuns|float|floatun|cmp|eq|ne|"
    r"lt|le|gt|ge|unord)[a-z]*df[0-9]?|sqrt|fabs|fmax|fmin|pow|exp|log|log10|sin|cos|tan|atan2|floor|ceil|round|"
    r"fmod|hypot|cbrt|__ieee754_[a-z0-9]*[a-eg-z0-9])$")
#: Double-precision FP instructions: Thumb (.f64) and A64 (arithmetic on d registers, conversions
#: to d). Moves and loads of d registers are not arithmetic and are left alone.
_DOUBLE_INSN = {
    "thumb": re.compile(r"\sv(add|sub|mul|nmul|div|sqrt|fma|fms|fnma|fnms|mla|mls|nmla|nmls|abs|neg|cmp|cmpe|maxnm|"
                        r"minnm|cvt[a-z]*)\.(f64|f32\.f64|f64\.f32)\b"),
    "a64": re.compile(r"\sf(add|sub|mul|nmul|div|sqrt|madd|msub|nmadd|nmsub|abs|neg|max|min|maxnm|minnm|cmp|cmpe|"
                      r"cvt)\s+d\d+"),
}


def _group(path: str) -> str:
    for group in ("solver", "driver", "firmware"):
        if f"/obj/{group}/" in path:
            return group
    return "library"


def _kind(section: str) -> str | None:
    if section.startswith(_SKIP):
        return None
    if section.startswith(".qpt_io"):
        return "io"
    if section.startswith((".rodata", ".srodata")):
        return "const"
    if section.startswith((".data", ".tdata", ".sdata", ".got", ".init_array", ".fini_array")) and not section.startswith(".data.rel.ro"):
        return "data" if not section.startswith((".init_array", ".fini_array")) else "code"
    if section.startswith(".data.rel.ro"):
        return "const"
    if section.startswith((".bss", ".tbss", ".sbss", "COMMON")):
        return "bss"
    return "code"


def map_footprint(map_path: Path, obj_dir: Path) -> dict[str, Any]:
    """Bytes per (group, kind) of ``map_path`` and the summary figures:
    ``solver_code_bytes`` / ``solver_const_bytes`` / ``solver_static_ram_bytes`` (solver + driver:
    code, constant data, data + bss), ``library_code_bytes``, ``solver_flash_bytes`` (what the solver
    puts in flash: code, constant data and initialised data's copy of the solver, the driver and
    the libraries they call, without the replay loop), ``image_flash_bytes`` (code, constant
    data and the initialised data's copy), ``image_ram_bytes`` (data + bss, without the frame
    buffer) and ``io_buffer_bytes``."""
    text = map_path.read_text(errors="replace")
    start = text.find("Linker script and memory map")
    lines = text[start:].splitlines() if start >= 0 else []
    sizes: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    pending: str | None = None
    for line in lines:
        if pending is not None:
            m = _WRAPPED.match(line)
            name, pending = pending, None
            if m:
                kind = _kind(name)
                if kind:
                    sizes[_group(m.group(3))][kind] += int(m.group(2), 16)
                continue
        m = _INPUT.match(line)
        if m:
            kind = _kind(m.group(1))
            if kind and not m.group(4).startswith(("0x", "load address")):
                sizes[_group(m.group(4))][kind] += int(m.group(3), 16)
            continue
        stripped = line.strip()
        if line.startswith(" ") and not line.startswith("  ") and stripped and " " not in stripped \
                and not stripped.startswith("*"):
            pending = stripped  # a long section name: its address, size and file on the next line
    groups = {g: dict(k) for g, k in sizes.items()}

    def total(kinds: tuple[str, ...], among: tuple[str, ...]) -> int:
        return sum(groups.get(g, {}).get(k, 0) for g in among for k in kinds)

    everything = ("solver", "driver", "firmware", "library")
    own = ("solver", "driver")
    return {"groups": groups,
            "solver_code_bytes": total(("code",), own), "solver_const_bytes": total(("const",), own),
            "solver_static_ram_bytes": total(("data", "bss"), own),
            "library_code_bytes": total(("code",), ("library",)),
            "solver_flash_bytes": total(("code", "const", "data"), ("solver", "driver", "library")),
            "image_flash_bytes": total(("code", "const", "data"), everything),
            "image_ram_bytes": total(("data", "bss"), everything), "io_buffer_bytes": total(("io",), everything)}


def double_precision_code(target: Target, elf: Path, obj_dir: Path) -> list[str]:
    """What in a float32 image is double precision: routines linked in (soft-float helpers, libm's
    double functions; found by name in the image's symbol table) and double-precision FP
    instructions in the solver's and driver's objects (for an FPU that executes them). Empty for
    a pure single-precision build."""
    nm = tool_path(f"{target.toolchain}-gcc").replace("-gcc", "-nm")
    found = []
    out = subprocess.run([nm, "--defined-only", str(elf)], capture_output=True, text=True, check=False).stdout
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[1] in "TtWw" and DOUBLE_ROUTINE.match(parts[2]):
            found.append(f"routine {parts[2]}")
    objdump = nm.replace("-nm", "-objdump")
    pattern = _DOUBLE_INSN["a64" if target.isa == "a64" else "thumb"]
    for group in ("solver", "driver"):
        for obj in sorted((obj_dir / group).glob("*.o")):
            disas = subprocess.run([objdump, "-d", "--no-show-raw-insn", str(obj)], capture_output=True, text=True,
                                   check=False).stdout
            hits = sum(1 for ln in disas.splitlines() if pattern.search(ln))
            if hits:
                found.append(f"{hits} double-precision instructions in {obj.name}")
    return sorted(set(found))
