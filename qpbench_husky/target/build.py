"""Building a firmware image for one (solver, target, precision), and the counting plugin.

Layer: target. The image is the same firmware source (``c/qpt_main.c``, the heap accounting, the
platform layer of the target) with one solver driver and the solver's C sources:

- ``daqp``: the cached sources of its PyPI sdist (:mod:`~qpbench_husky.codegen.daqp_source`);
- ``osqp``: OSQP's own code generation, embedded mode 2 (matrix values updated per step), on the
  fixed-size masked MPC structure of the host C path (one image per formulation and horizon);
- ``qoco``: the QOCO sources shipped in ``cvxpygen``, as the host C path copies them.

float32 builds define the solver's single-precision switch, ``-fsingle-precision-constant`` and
pre-include ``codegen/c/qpb_single.h`` (``sqrt`` -> ``sqrtf`` ...), and are then checked for any
double-precision code left (:func:`~qpbench_husky.target.linkmap.double_precision_code`). Images
are built once into the cache (:func:`~qpbench_husky.codegen.daqp_source.cache_root`), in a fresh
folder renamed into place, keyed by a fingerprint of everything that goes into them.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import json
import logging
import os
import shutil
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..atomic import atomic_write_text
from ..codegen.daqp_source import cache_root, daqp_sources, daqp_version
from ..errors import ImageTooLargeError, InputError, SolverError
from .table import Target
from .toolchain import require, tool_path

__all__ = ["TARGET_SOLVERS", "PRECISIONS", "Image", "build_image", "built_image", "plugin_library", "check_build"]

log = logging.getLogger(__name__)

#: Solvers with a target build (each in float64 and float32).
TARGET_SOLVERS: tuple[str, ...] = ("daqp", "osqp", "qoco")
PRECISIONS: tuple[str, ...] = ("float64", "float32")
_C = importlib.resources.files("qpbench_husky.target").joinpath("c")
_PLUGIN = importlib.resources.files("qpbench_husky.target").joinpath("plugin")
#: The pre-include of single-precision builds, shared with the host C path.
_SINGLE_H = importlib.resources.files("qpbench_husky.codegen").joinpath("c", "qpb_single.h")
_COMMON_FLAGS = ("-O2", "-g", "-ffunction-sections", "-fdata-sections", "-Wall", "-Wno-unused", "-std=gnu99")
_WRAPS = ("-Wl,--wrap=malloc", "-Wl,--wrap=calloc", "-Wl,--wrap=realloc", "-Wl,--wrap=free")


@dataclass(frozen=True)
class Image:
    """A built firmware image: ``elf``, its link ``map``, and ``meta`` (image.json: marker
    addresses, float width, footprint, double-precision code found)."""

    solver: str
    target: str
    precision: str
    formulation: str | None
    horizon: int | None
    root: Path
    meta: dict[str, Any]

    @property
    def elf(self) -> Path:
        return self.root / "image.elf"

    @property
    def map(self) -> Path:
        return self.root / "image.map"


def check_build(solver: str, precision: str) -> None:
    """:class:`InputError` for a solver without a target build, or an unknown precision."""
    if solver not in TARGET_SOLVERS:
        raise InputError(f"solver {solver!r} has no target build (target builds: {', '.join(TARGET_SOLVERS)})")
    if precision not in PRECISIONS:
        raise InputError(f"unknown precision {precision!r} (choose from {', '.join(PRECISIONS)})")


def _prefix(target: Target) -> str:
    return target.toolchain + "-"


def _run(cmd: list[str], what: str, cwd: Path | None = None) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=cwd)
    if proc.returncode != 0:
        lines = [ln for ln in (proc.stderr or proc.stdout).splitlines() if ln.strip()]
        errors = [ln for ln in lines if ("error" in ln or "undefined reference" in ln) and "collect2" not in ln] or lines
        full = [ln for ln in lines if "will not fit in region" in ln or "overflowed by" in ln]
        if full:
            raise ImageTooLargeError(f"{what}: the image does not fit the emulated machine's memory "
                                     f"({full[0].split(': ', 1)[-1].strip()[:200]})")
        raise SolverError(f"{what} failed: {(errors[0] if errors else 'no output').strip()[:300]}")
    return proc.stdout


def _solver_sources(solver: str, precision: str, formulation: str | None, horizon: int | None,
                    work: Path) -> tuple[list[Path], list[str], list[str]]:
    """(sources, include flags, defines) of the solver, staged under ``work`` when generated."""
    single = precision == "float32"
    if solver == "daqp":
        csrc = daqp_sources()
        return (sorted((csrc / "src").glob("*.c")), [f"-I{csrc / 'include'}"],
                ["DAQP_SINGLE_PRECISION"] if single else [])
    from ..codegen.project import write_project

    project = write_project(solver, formulation or "dense", work / "gen", precision=precision, horizon=horizon or 5)
    root = project.root
    if solver == "osqp":
        sol = root / "solver"
        sources = sorted((sol / "src").glob("*.c")) + [sol / "qpb_workspace.c"]
        return sources, [f"-I{sol / 'inc' / 'public'}", f"-I{sol / 'inc' / 'private'}", f"-I{sol}", f"-I{root}"], []
    q = root / "solver" / "qoco"
    sources = sorted(p for d in ("src", "algebra/builtin", "lib/amd", "lib/qdldl/src") for p in (q / d).glob("*.c")
                     if not p.name.startswith("timer_"))
    incs = [f"-I{q / d}" for d in ("include", "algebra", "algebra/builtin", "lib/amd", "lib/qdldl/include")]
    return sources, incs, ["NTIMER"] + (["QOCO_SINGLE_PRECISION"] if single else [])


def _platform_sources(target: Target) -> list[str]:
    if target.platform == "linux":
        return ["qpt_linux.c"]
    return ["qpt_cortexm.c", "qpt_semihost.c"]


def build_image(solver: str, target: Target, precision: str, out: Path, formulation: str | None = None,
                horizon: int | None = None) -> Image:
    """Compile and link the image into the folder ``out`` (created). Raises
    :class:`~qpbench_husky.errors.SolverError` naming the first compiler error."""
    from .linkmap import double_precision_code, map_footprint

    check_build(solver, precision)
    require(target, run=False)
    out.mkdir(parents=True, exist_ok=True)
    cc = tool_path(f"{target.toolchain}-gcc")
    single = precision == "float32"
    with importlib.resources.as_file(_C) as c_dir:
        sources, incs, solver_defines = _solver_sources(solver, precision, formulation, horizon, out)
        defines = [*solver_defines, *target.defines, *(["QPT_SINGLE"] if single else [])]
        flags = [*target.cflags, *_COMMON_FLAGS, *incs, f"-I{c_dir}", *(f"-D{d}" for d in defines)]
        if single:
            with importlib.resources.as_file(_SINGLE_H) as single_h:
                flags += ["-fsingle-precision-constant", "-include", str(single_h)]
        units = ([(p, "solver") for p in sources] + [(c_dir / f"qpt_{solver}.c", "driver")]
                 + [(c_dir / n, "firmware") for n in ("qpt_main.c", "qpt_heap.c", *_platform_sources(target))])
        objects: list[Path] = []
        for group in ("solver", "driver", "firmware"):
            (out / "obj" / group).mkdir(parents=True, exist_ok=True)

        def compile_one(item: tuple[Path, str]) -> Path:
            src, group = item
            obj = out / "obj" / group / (src.stem + ".o")
            _run([cc, *flags, "-c", str(src), "-o", str(obj)], f"compiling {src.name} for {target.name}")
            return obj

        with ThreadPoolExecutor(max_workers=2) as pool:
            objects = list(pool.map(compile_one, units))
        link = [cc, *target.cflags, "-Wl,--gc-sections", f"-Wl,-Map={out / 'image.map'}", *_WRAPS]
        if target.platform != "linux":
            link += ["-nostartfiles", "--specs=nano.specs", f"-L{c_dir}", "-T", str(c_dir / (target.ldscript or ""))]
        _run([*link, *map(str, objects), "-lm", "-o", str(out / "image.elf")], f"linking the {solver} image for {target.name}")
    nm = tool_path(f"{target.toolchain}-gcc").replace("-gcc", "-nm")
    symbols = {}
    for line in _run([nm, str(out / "image.elf")], "nm").splitlines():
        parts = line.split()
        if len(parts) == 3:
            symbols[parts[2]] = int(parts[0], 16)
    markers = ("qpt_mark_begin", "qpt_mark_end", "qpt_mark_phase")
    if any(m not in symbols for m in markers) or len({symbols[m] for m in markers}) != len(markers):
        raise SolverError("the image lacks three distinct marker functions qpt_mark_begin/end/phase")
    footprint = map_footprint(out / "image.map", out / "obj")
    doubles = double_precision_code(target, out / "image.elf", out / "obj") if single else []
    meta = {"solver": solver, "target": target.name, "precision": precision, "formulation": formulation,
            "horizon": horizon, "real_bytes": 4 if single else 8, "isa": target.isa,
            "mark_begin": symbols["qpt_mark_begin"] & ~1, "mark_end": symbols["qpt_mark_end"] & ~1,
            "mark_phase": symbols["qpt_mark_phase"] & ~1,
            "cflags": flags, "footprint": footprint, "double_precision_code": doubles,
            "compiler": _run([cc, "--version"], "compiler version").splitlines()[0]}
    (out / "image.json").write_text(json.dumps(meta, indent=1))
    return Image(solver, target.name, precision, formulation, horizon, out, meta)


def _fingerprint(solver: str, target: Target, precision: str) -> str:
    h = hashlib.sha256()
    with importlib.resources.as_file(_C) as c_dir:
        for p in sorted(c_dir.iterdir()):
            if p.is_file():
                h.update(p.name.encode() + p.read_bytes())
    for module in ("build.py", "linkmap.py"):
        h.update(Path(__file__).with_name(module).read_bytes())
    h.update(_SINGLE_H.read_bytes())
    # only what goes into the build (a target differing in clock or cycle model shares the code)
    h.update(repr([getattr(target, k) for k in ("toolchain", "platform", "ldscript", "cflags", "defines")]).encode())
    from importlib.metadata import version

    h.update({"daqp": daqp_version, "osqp": lambda: version("osqp"), "qoco": lambda: version("cvxpygen")}[solver]().encode())
    h.update((precision + shutil.which(f"{target.toolchain}-gcc").__str__()).encode())
    return h.hexdigest()[:12]


def built_image(solver: str, target: Target, precision: str, formulation: str | None = None,
                horizon: int | None = None) -> Image:
    """The image for these options, built once into the cache (OSQP: per formulation and horizon;
    the other solvers take any QP, so those are ignored)."""
    check_build(solver, precision)
    if solver != "osqp":
        formulation, horizon = None, None
    else:
        formulation, horizon = formulation or "dense", horizon or 5
    base = cache_root() / "images"
    shape = f"-{formulation}-N{horizon}" if formulation else ""
    root = base / f"{solver}-{target.name}-{precision}{shape}-{_fingerprint(solver, target, precision)}"
    meta_file = root / "image.json"
    if meta_file.exists():
        return Image(solver, target.name, precision, formulation, horizon, root, json.loads(meta_file.read_text()))
    too_large = root.with_name(root.name + ".too-large")  # the linker's verdict, kept: the same inputs give it again
    if too_large.exists():
        raise ImageTooLargeError(too_large.read_text())
    base.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}.", dir=base))
    try:
        try:
            build_image(solver, target, precision, tmp, formulation, horizon)
        except ImageTooLargeError as exc:  # every cell of that shape would build and link it again
            atomic_write_text(too_large, str(exc))
            raise
        try:
            os.rename(tmp, root)
        except OSError:
            if not meta_file.exists():
                raise
            shutil.rmtree(tmp, ignore_errors=True)  # another process finished first
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log.info("built %s", root)
    return Image(solver, target.name, precision, formulation, horizon, root, json.loads(meta_file.read_text()))


def plugin_library() -> Path:
    """The counting plugin (``plugin/qpt_counter.c``), built with the host's gcc at first use."""
    with importlib.resources.as_file(_PLUGIN) as pdir:
        source = pdir / "qpt_counter.c"
        digest = hashlib.sha256(source.read_bytes() + (pdir / "qpt_plugin_api.h").read_bytes()).hexdigest()[:12]
        lib = cache_root() / "plugin" / f"libqpt_counter-{digest}.so"
        if lib.exists():
            return lib
        lib.parent.mkdir(parents=True, exist_ok=True)
        tmp = lib.with_name(f".{lib.name}.{os.getpid()}.tmp")
        _run([tool_path("gcc"), "-O2", "-shared", "-fPIC", "-Wall", f"-I{pdir}", str(source), "-o", str(tmp)],
             "building the counting plugin")
        os.replace(tmp, lib)
    return lib
