"""What the target tests share: whether the toolchain and DAQP's sources are here (skip markers
naming what is missing; ``.ci/run`` installs the tools), and the private image cache the
``target_cache`` fixture of ``conftest.py`` sets up."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from qpbench_husky.codegen.daqp_source import CACHE_ENV, daqp_sources_present
from qpbench_husky.target.toolchain import check_tools

__all__ = ["MISSING_TOOLS", "DAQP_SOURCES", "needs_tools", "needs_daqp", "private_cache", "PROBLEMS"]

PROBLEMS = Path(__file__).resolve().parent.parent / "problems"
MISSING_TOOLS = [s.tool.name for s in check_tools() if not s.present]
DAQP_SOURCES = daqp_sources_present()
needs_tools = pytest.mark.skipif(bool(MISSING_TOOLS), reason=f"target toolchain missing here: {', '.join(MISSING_TOOLS)} "
                                                              "(.ci/run installs it with apt-get)")
needs_daqp = pytest.mark.skipif(DAQP_SOURCES is None,
                                reason="DAQP's C sources are not fetched (`qpbench-husky target fetch`)")


def private_cache(cache: Path) -> Iterator[Path]:
    """Make ``cache`` the image cache (holding a link to the fetched DAQP sources) for the test
    session; workers inherit the variable."""
    if DAQP_SOURCES is not None:
        (cache / "sources").mkdir()
        os.symlink(DAQP_SOURCES.parent, cache / "sources" / DAQP_SOURCES.parent.name)
    old = os.environ.get(CACHE_ENV)
    os.environ[CACHE_ENV] = str(cache)
    yield cache
    if old is None:
        os.environ.pop(CACHE_ENV, None)
    else:
        os.environ[CACHE_ENV] = old
