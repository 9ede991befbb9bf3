"""The table of embedded targets: data (``targets.toml`` shipped in this package, plus the user's
TOML files), checked when loaded.

Layer: target (beside codegen). A target is a QEMU machine (``qemu-system``: bare-metal Cortex-M,
semihosting), a Linux user-mode CPU (``qemu-user``: Cortex-A) or a real ``board`` (firmware built
here, run there, its cycle counts imported), with the compiler flags of its core, the precision of
its FPU, a reference part (clock, RAM and flash) and a cycle model: cycles per executed instruction
of each class the counting plugin reports, as a low and a high figure, with its source.

User targets: TOML files of the same form, named by the environment variable
:data:`TARGETS_ENV` (several separated by ``os.pathsep``); the CLI's ``--targets FILE`` sets it for
its run, so worker processes see the same table. ``extends = "NAME"`` starts from another target's
keys. A malformed file is refused with one line naming the file, the target and the key.

Keys of a target: ``description``, ``kind``, ``toolchain`` (``arm-none-eabi`` or
``aarch64-linux-gnu``), ``qemu`` and (``qemu-system``) ``machine``, ``cpu``; ``isa`` (``thumb``,
``a64``), ``platform`` (``cortex-m``, ``cortex-m-board``, ``linux``), ``ldscript`` (Cortex-M),
``cflags`` (list), ``defines`` (list, optional), ``fpu_precision`` (``float32``, ``float64``),
``systick_hz`` (optional: the SysTick clock of the emulated board), ``part``, ``clock_hz``,
``ram_bytes``, ``flash_bytes`` (0: none), ``cycle_source``, ``instruction_budget`` (optional:
instructions one QP may take before its row is a ``timeout``, default
:data:`DEFAULT_INSTRUCTION_BUDGET`) and the table ``cpi`` (class -> ``[low, high]``, every class of
:data:`INSTRUCTION_CLASSES` and ``multi_regs``).
"""

from __future__ import annotations

import importlib.resources
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InputError

__all__ = ["Target", "INSTRUCTION_CLASSES", "CPI_KEYS", "TARGETS_ENV", "load_targets", "get_target",
           "target_names", "KINDS", "DEFAULT_INSTRUCTION_BUDGET"]

#: Environment variable naming user target files (``os.pathsep``-separated).
TARGETS_ENV = "QPBENCH_HUSKY_TARGETS"
#: Instruction classes counted by the plugin, in its record order (``plugin/qpt_counter.c``).
INSTRUCTION_CLASSES: tuple[str, ...] = (
    "alu", "mul", "div", "load", "store", "load_multi", "store_multi", "branch", "fp_load", "fp_store",
    "fp_load_multi", "fp_store_multi", "fp_addmul_f32", "fp_addmul_f64", "fp_mac_f32", "fp_mac_f64",
    "fp_divsqrt_f32", "fp_divsqrt_f64", "fp_other")
#: Keys of a cycle model: the classes, then the per-register charge of load/store-multiple.
CPI_KEYS: tuple[str, ...] = (*INSTRUCTION_CLASSES, "multi_regs")
KINDS = ("qemu-system", "qemu-user", "board")
#: Instructions one QP may execute before its answer counts as a ``timeout`` (a target's default).
DEFAULT_INSTRUCTION_BUDGET = 500_000_000
_PLATFORMS = ("cortex-m", "cortex-m-board", "linux")
_TOOLCHAINS = ("arm-none-eabi", "aarch64-linux-gnu")


@dataclass(frozen=True)
class Target:
    """One row of the targets table (see the module docstring for the keys). ``cpi`` maps each of
    :data:`CPI_KEYS` to (low, high) cycles; ``source`` is the file it came from."""

    name: str
    description: str
    kind: str
    toolchain: str
    qemu: str | None
    machine: str | None
    cpu: str | None
    isa: str
    platform: str
    ldscript: str | None
    cflags: tuple[str, ...]
    defines: tuple[str, ...]
    fpu_precision: str
    systick_hz: float | None
    part: str
    clock_hz: float
    ram_bytes: int
    flash_bytes: int
    cycle_source: str
    cpi: Mapping[str, tuple[float, float]]
    source: str
    instruction_budget: int = DEFAULT_INSTRUCTION_BUDGET

    @property
    def emulated(self) -> bool:
        """True when QEMU runs the firmware here (not a board)."""
        return self.kind != "board"

    @property
    def instructions_per_tick(self) -> float | None:
        """Guest instructions per SysTick tick under ``-icount shift=0`` (1 ns of virtual time per
        instruction), None without a SysTick."""
        return None if not self.systick_hz else 1e9 / self.systick_hz

    def cycles(self, mix: Mapping[str, int]) -> tuple[float, float]:
        """(low, high) cycle estimate of an instruction mix (class -> count, ``multi_regs`` too)."""
        low = sum(self.cpi[k][0] * mix.get(k, 0) for k in CPI_KEYS)
        high = sum(self.cpi[k][1] * mix.get(k, 0) for k in CPI_KEYS)
        return float(low), float(high)


def _fail(where: str, message: str) -> InputError:
    return InputError(f"{where}: {message}")


def _number(where: str, row: Mapping[str, Any], key: str, positive: bool = True, optional: bool = False) -> Any:
    if key not in row:
        if optional:
            return None
        raise _fail(where, f"missing key {key!r}")
    value = row[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or (value <= 0 if positive else value < 0):
        raise _fail(where, f"{key} must be a {'positive' if positive else 'non-negative'} number, got {value!r}")
    return value


def _text(where: str, row: Mapping[str, Any], key: str, choices: tuple[str, ...] | None = None,
          optional: bool = False) -> Any:
    if key not in row:
        if optional:
            return None
        raise _fail(where, f"missing key {key!r}")
    value = row[key]
    if not isinstance(value, str) or not value:
        raise _fail(where, f"{key} must be a non-empty string, got {value!r}")
    if choices is not None and value not in choices:
        raise _fail(where, f"{key} {value!r} is not one of {', '.join(choices)}")
    return value


def _strings(where: str, row: Mapping[str, Any], key: str) -> tuple[str, ...]:
    value = row.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise _fail(where, f"{key} must be a list of strings")
    return tuple(value)


def _cpi(where: str, row: Mapping[str, Any]) -> dict[str, tuple[float, float]]:
    table = row.get("cpi")
    if not isinstance(table, Mapping):
        raise _fail(where, "missing table 'cpi' (cycles per instruction class, [low, high])")
    unknown = sorted(set(table) - set(CPI_KEYS))
    if unknown:
        raise _fail(where, f"cpi: unknown class {unknown[0]!r} (classes: {', '.join(CPI_KEYS)})")
    out = {}
    for key in CPI_KEYS:
        pair = table.get(key)
        if not (isinstance(pair, list) and len(pair) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0 for v in pair)
                and pair[0] <= pair[1]):
            raise _fail(where, f"cpi.{key} must be [low, high] with 0 <= low <= high, got {pair!r}")
        out[key] = (float(pair[0]), float(pair[1]))
    return out


def _build(name: str, row: Mapping[str, Any], source: str) -> Target:
    where = f"targets file {source}: target {name!r}"
    kind = _text(where, row, "kind", KINDS)
    emulated = kind != "board"
    platform = _text(where, row, "platform", _PLATFORMS)
    return Target(
        name=name, description=_text(where, row, "description"), kind=kind,
        toolchain=_text(where, row, "toolchain", _TOOLCHAINS),
        qemu=_text(where, row, "qemu") if emulated else row.get("qemu"),
        machine=_text(where, row, "machine") if kind == "qemu-system" else None,
        cpu=_text(where, row, "cpu") if kind == "qemu-system" else None,
        isa=_text(where, row, "isa", ("thumb", "a64")), platform=platform,
        ldscript=_text(where, row, "ldscript") if platform != "linux" else None,
        cflags=_strings(where, row, "cflags"), defines=_strings(where, row, "defines"),
        fpu_precision=_text(where, row, "fpu_precision", ("float32", "float64")),
        systick_hz=_number(where, row, "systick_hz", optional=True),
        part=_text(where, row, "part"), clock_hz=float(_number(where, row, "clock_hz")),
        ram_bytes=int(_number(where, row, "ram_bytes")), flash_bytes=int(_number(where, row, "flash_bytes", positive=False)),
        cycle_source=_text(where, row, "cycle_source"), cpi=_cpi(where, row), source=source,
        instruction_budget=int(_number(where, row, "instruction_budget", optional=True) or DEFAULT_INSTRUCTION_BUDGET))


def _read(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise InputError(f"targets file {path}: cannot be read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"targets file {path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise InputError(f"targets file {path}: not UTF-8 text (TOML files are UTF-8)") from None
    for name, row in data.items():
        if not isinstance(row, dict):
            raise InputError(f"targets file {path}: {name!r} is not a table ([{name}] with the target's keys)")
    return data


def _user_files() -> list[Path]:
    return [Path(p) for p in os.environ.get(TARGETS_ENV, "").split(os.pathsep) if p.strip()]


def load_targets(files: list[Path] | None = None) -> dict[str, Target]:
    """Every target: the shipped table, then the user files (``files``, default the ones named by
    :data:`TARGETS_ENV`), a later definition replacing an earlier one of the same name.
    Raises :class:`~qpbench_husky.errors.InputError` on a malformed file."""
    shipped = importlib.resources.files("qpbench_husky.target").joinpath("targets.toml")
    raw: dict[str, tuple[dict[str, Any], str]] = {}
    with importlib.resources.as_file(shipped) as path:
        for name, row in _read(Path(path)).items():
            raw[name] = (row, "targets.toml (shipped)")
    for path in (_user_files() if files is None else files):
        for name, row in _read(path).items():
            raw[name] = (row, str(path))
    out: dict[str, Target] = {}
    for name, (row, source) in raw.items():
        merged = dict(row)
        seen = {name}
        while "extends" in merged:
            base = merged.pop("extends")
            if not isinstance(base, str) or base not in raw or base in seen:
                raise InputError(f"targets file {source}: target {name!r}: extends {base!r}, "
                                 "which is not a target defined before it (or forms a cycle)")
            seen.add(base)
            merged = {**raw[base][0], **merged}
        out[name] = _build(name, merged, source)
    return out


def target_names() -> tuple[str, ...]:
    """Names of every target (shipped and the user's)."""
    return tuple(load_targets())


def get_target(name: str, option: str = "--target") -> Target:
    """The target called ``name``; :class:`InputError` naming the known ones otherwise."""
    targets = load_targets()
    if name not in targets:
        raise InputError(f"{option}: unknown target {name!r} (choose from {', '.join(targets)}; add one in a "
                         f"TOML file named by {TARGETS_ENV} or --targets)")
    return targets[name]
