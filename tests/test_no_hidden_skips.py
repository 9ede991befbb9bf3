"""No test skips when a module of this package, or a required dependency, does not import: such a
break must fail the suite, not shrink it (skips stay for what a machine may lack: a browser, the
target toolchain, data beside the repository, platform-limited wheels)."""

from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PACKAGE = "qpbench_husky"


def required_imports() -> set[str]:
    """Import names of the package and of its unconditional dependencies (pyproject.toml; a
    distribution's name with '-' as '_', which is its import name for those the tests import)."""
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    names = {PACKAGE}
    for dep in deps:
        if ";" not in dep:  # platform-limited wheels may be absent
            names.add(re.split(r"[<>=!~\[ ]", dep, maxsplit=1)[0].lower().replace("-", "_"))
    return names


def _root(name: str) -> str:
    return name.split(".", 1)[0]


def hidden_skips(source: str, required: set[str]) -> list[str]:
    """``importorskip``/``find_spec`` of a required module, or an import of one in a ``try`` whose
    handler catches ImportError, in ``source``: one entry per place, with its line."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            arg = node.args[0].value
            if name in ("importorskip", "find_spec") and isinstance(arg, str) and _root(arg) in required:
                out.append(f"line {node.lineno}: {name}({arg!r})")
        if isinstance(node, ast.Try):
            caught = {ast.unparse(h.type) for h in node.handlers if h.type is not None}
            if not caught & {"ImportError", "ModuleNotFoundError", "(ImportError, ModuleNotFoundError)"}:
                continue
            for stmt in node.body:
                for sub in ast.walk(stmt):
                    mods = ([a.name for a in sub.names] if isinstance(sub, ast.Import)
                            else [sub.module or ""] if isinstance(sub, ast.ImportFrom) else [])
                    out.extend(f"line {sub.lineno}: import {m} guarded by except ImportError"
                               for m in mods if _root(m) in required)
    return out


def test_no_test_skips_on_a_module_of_the_package_or_a_required_dependency() -> None:
    required = required_imports()
    assert {"qpbench_husky", "distributed", "numpy", "qpsolvers"} <= required
    bad = [f"{path.relative_to(REPO)}: {entry}" for path in sorted((REPO / "tests").glob("*.py"))
           for entry in hidden_skips(path.read_text(), required)]
    assert not bad, "\n".join(bad)


def test_the_check_finds_each_form() -> None:
    required = {"qpbench_husky", "distributed"}
    source = ('import pytest\nimport importlib.util\n'
              'x = pytest.importorskip("qpbench_husky.codegen.facts")\n'
              'y = pytest.importorskip("distributed")\n'
              'z = pytest.importorskip("casadi")\n'  # an optional extra: may skip
              'w = importlib.util.find_spec("qpbench_husky.x")\n'
              'try:\n    from qpbench_husky.codegen import facts\nexcept ImportError:\n    facts = None\n'
              'try:\n    import casadi\nexcept ImportError:\n    casadi = None\n')
    found = sorted(hidden_skips(source, required), key=lambda f: int(f.split(":")[0].split()[1]))
    assert [f.split(":")[0] for f in found] == ["line 3", "line 4", "line 6", "line 8"], found
