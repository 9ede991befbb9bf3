"""Footprint of a built C project: bytes of code and of static data, from binutils' ``size``.

Layer: codegen (just above bench). Measured on ``libqpb_mpc_static.a`` (the solver and the driver, without
the allocation-counting shim): ``text`` (code and read-only data) is the code size, ``data + bss``
the static data. Heap memory is not in these numbers: OSQP's generated code has none, QOCO
allocates its workspace at setup (the shim's byte count, :attr:`CSolver.alloc_bytes`, measures it).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import asdict, dataclass

from ..errors import SolverError
from .project import CProject

__all__ = ["Footprint", "footprint"]


@dataclass(frozen=True)
class Footprint:
    """Sizes in bytes: ``code_bytes`` (text), ``data_bytes`` (data + bss)."""

    code_bytes: int
    data_bytes: int


def footprint(project: CProject) -> Footprint:
    """``size -t`` totals of the project's static library (cached in the build folder)."""
    cache = project.build_dir / "footprint.json"
    if cache.exists():
        return Footprint(**json.loads(cache.read_text()))
    size = shutil.which("size")
    if size is None:
        raise SolverError("binutils' size not found (install Debian's binutils)")
    archive = project.build_dir / "libqpb_mpc_static.a"
    proc = subprocess.run([size, "-t", str(archive)], capture_output=True, text=True, check=False)
    totals = [ln.split() for ln in proc.stdout.splitlines() if "(TOTALS)" in ln]
    if proc.returncode != 0 or not totals:
        raise SolverError(f"size failed on {archive}: {proc.stderr.strip()[:200]}")
    text, data, bss = (int(v) for v in totals[0][:3])
    result = Footprint(code_bytes=text, data_bytes=data + bss)
    cache.write_text(json.dumps(asdict(result)))
    return result
