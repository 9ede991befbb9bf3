"""The package's import graph: every module imports, no import cycles, layers point one way.

Layers, lowest first (``docs/CONTRACTS.md``): robot -> sim -> controller -> log -> execution -> bench ->
codegen -> target -> closedloop -> report -> campaign -> cli. A module may import its own layer and the layers below it,
plus the base modules (``errors``, ``threads``, ``envinfo``, ``solvers``, ``outcomes``,
``vocabulary``, ``answer``, ``tables``, ``atomic``, ``output``, and the ``adapters`` package of solver
functions), which import no layer at all. The controller never imports PyBullet.
Every import counts, also those inside functions and under ``TYPE_CHECKING``: a lazy import hides a
dependency from the interpreter, not from the reader.
"""

from __future__ import annotations

import ast
import importlib
import pkgutil
from pathlib import Path

import pytest

import qpbench_husky

PACKAGE = "qpbench_husky"
ROOT = Path(qpbench_husky.__file__).resolve().parent
LAYERS: tuple[str, ...] = ("base", "robot", "sim", "controller", "log", "execution", "bench", "codegen", "target",
                           "closedloop", "report", "campaign", "cli")
BASE_MODULES = frozenset({"errors", "threads", "envinfo", "solvers", "outcomes", "vocabulary", "answer", "tables", "output",
                          "atomic", "state", "adapters"})
#: Top-level modules of the run loop, layer closedloop (they move into closedloop/).
CLOSEDLOOP_MODULES = frozenset({"runner", "scenarios", "scenarios_walking"})

#: Cycles and layer breaks that remain in modules other work streams are changing (each entry is
#: removed when its fix lands; a listed problem that is gone shows as XPASS).
KNOWN_CYCLES: tuple[frozenset[str], ...] = ()
KNOWN_LAYER_BREAKS: tuple[tuple[str, str], ...] = ()


def all_modules() -> list[str]:
    names = [PACKAGE]
    for info in pkgutil.walk_packages([str(ROOT)], prefix=PACKAGE + "."):
        names.append(info.name)
    return sorted(names)


def module_path(name: str) -> Path:
    rel = Path(*name.split(".")[1:])
    package = ROOT / rel / "__init__.py"
    return package if package.exists() else (ROOT / rel).with_suffix(".py")


def is_module(name: str) -> bool:
    return name.startswith(PACKAGE) and module_path(name).exists()


def imports_of(name: str) -> set[str]:
    """Modules of the package that ``name`` imports (anywhere in its body)."""
    path = module_path(name)
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text(), str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names if alias.name.startswith(PACKAGE))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = name.split(".")
                base_parts = parts if is_package else parts[:-1]
                base_parts = base_parts[:len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            if not base.startswith(PACKAGE):
                continue
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                out.add(sub if is_module(sub) else base)
    out.discard(name)
    return {m for m in out if is_module(m)}


def layer_of(name: str) -> str:
    parts = name.split(".")
    if len(parts) == 1:
        return "cli"  # the package itself may re-export anything
    top = parts[1]
    if top in BASE_MODULES:
        return "base"
    if top in CLOSEDLOOP_MODULES:
        return "closedloop"
    if top == "__main__":
        return "cli"
    return top


def import_graph() -> dict[str, set[str]]:
    return {name: imports_of(name) for name in all_modules()}


def find_cycles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[frozenset[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(frozenset(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def layer_breaks(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    rank = {layer: i for i, layer in enumerate(LAYERS)}
    return sorted((a, b) for a, targets in graph.items() for b in targets
                  if rank[layer_of(b)] > rank[layer_of(a)])


GRAPH = import_graph()


@pytest.mark.parametrize("name", all_modules())
def test_every_module_imports(name: str) -> None:
    importlib.import_module(name)


def test_layers_are_known() -> None:
    unknown = sorted({layer_of(m) for m in GRAPH} - set(LAYERS))
    assert not unknown, f"modules outside every layer: {unknown}"


def test_no_import_cycles() -> None:
    cycles = [sorted(c) for c in find_cycles(GRAPH) if c not in KNOWN_CYCLES]
    assert not cycles, f"import cycles: {cycles}"


def test_layers_point_one_way() -> None:
    breaks = [b for b in layer_breaks(GRAPH) if b not in KNOWN_LAYER_BREAKS]
    assert not breaks, "imports against the layer order (importer -> imported): " + "; ".join(
        f"{a} -> {b}" for a, b in breaks)


def test_the_controller_never_imports_pybullet() -> None:
    offenders = []
    for name in GRAPH:
        if layer_of(name) != "controller":
            continue
        tree = ast.parse(module_path(name).read_text())
        for node in ast.walk(tree):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import)
                    else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [name for m in mods if m.split(".")[0] == "pybullet"]
    assert not offenders


def package_of(name: str) -> str:
    """The package a module belongs to (a package ``__init__`` is its own package)."""
    return name if module_path(name).name == "__init__.py" else name.rpartition(".")[0]


def private_imports(name: str, tree: ast.Module | None = None) -> list[str]:
    """``importer -> module.name`` for every private (underscore) name, or private module, that module
    ``name`` imports from a package other than its own (anywhere in its body)."""
    path = module_path(name)
    tree = tree if tree is not None else ast.parse(path.read_text(), str(path))
    own = package_of(name)
    base_parts = own.split(".")
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(base_parts[:len(base_parts) - (node.level - 1)] + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            if not base.startswith(PACKAGE):
                continue
            targets = [(base, alias.name) for alias in node.names]
        elif isinstance(node, ast.Import):
            targets = [(alias.name.rpartition(".")[0], alias.name.rpartition(".")[2]) for alias in node.names
                       if alias.name.startswith(PACKAGE + ".")]
        else:
            continue
        for source, attr in targets:
            full = f"{source}.{attr}"
            module = full if is_module(full) else source  # ``from pkg import module`` or ``from module import name``
            parts = [*module.split(".")[1:], *([] if module == full else [attr])]
            private = [p for p in parts if p.startswith("_") and not (p.startswith("__") and p.endswith("__"))]
            if private and package_of(module) != own:
                out.append(f"{name} -> {full}")
    return out


def test_no_module_imports_another_packages_private_name() -> None:
    found = [edge for name in GRAPH for edge in private_imports(name)]
    assert not found, "private names imported across packages: " + "; ".join(found)


def test_the_private_import_check_sees_names_and_modules() -> None:
    source = ("from ..bench.worker_child import _die_with_parent\n"
              "from ..cli import _log_options\n"
              "from .experiment import _simulate\n"
              "from ..bench.worker import SolverWorker\n"
              "import qpbench_husky.cli._log_options\n")
    found = private_imports("qpbench_husky.closedloop.child", ast.parse(source))
    assert found == ["qpbench_husky.closedloop.child -> qpbench_husky.bench.worker_child._die_with_parent",
                     "qpbench_husky.closedloop.child -> qpbench_husky.cli._log_options",
                     "qpbench_husky.closedloop.child -> qpbench_husky.cli._log_options"]
    # within its own package a module may use the package's private helpers
    assert private_imports("qpbench_husky.cli.export", ast.parse("from ._log_options import x\n")) == []


def test_the_checker_finds_a_cycle_and_a_layer_break() -> None:
    graph = {"qpbench_husky.bench.a": {"qpbench_husky.bench.b"}, "qpbench_husky.bench.b": {"qpbench_husky.bench.a"},
             "qpbench_husky.sim.x": {"qpbench_husky.report.y"}, "qpbench_husky.report.y": set()}
    assert find_cycles(graph) == [frozenset({"qpbench_husky.bench.a", "qpbench_husky.bench.b"})]
    assert layer_breaks(graph) == [("qpbench_husky.sim.x", "qpbench_husky.report.y")]


@pytest.mark.parametrize("cycle", KNOWN_CYCLES, ids=lambda c: " <-> ".join(sorted(c)))
@pytest.mark.xfail(reason="cycle in modules another work stream is changing", strict=False)
def test_known_cycle_is_gone(cycle: frozenset[str]) -> None:
    assert cycle not in find_cycles(GRAPH)


@pytest.mark.parametrize("edge", KNOWN_LAYER_BREAKS, ids=lambda e: " -> ".join(e))
@pytest.mark.xfail(reason="layer break in a module another work stream is changing", strict=False)
def test_known_layer_break_is_gone(edge: tuple[str, str]) -> None:
    assert edge not in layer_breaks(GRAPH)


def test_every_exception_of_the_package_derives_from_qpbench_error() -> None:
    from qpbench_husky.errors import QpbenchError

    strays = []
    for name in GRAPH:
        module = importlib.import_module(name)
        for attr, value in vars(module).items():
            if (isinstance(value, type) and issubclass(value, BaseException) and value.__module__ == name
                    and not issubclass(value, QpbenchError)):
                strays.append(f"{name}.{attr}")
    assert not strays


def test_a_native_backend_that_does_not_import_is_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    from qpbench_husky.bench.native import registry
    from qpbench_husky.errors import SolverError

    monkeypatch.setitem(registry._MODULES, "no_such_backend", "NoSuchBackend")
    with pytest.raises(SolverError, match="native backend no_such_backend does not import"):
        registry._load_backends()


#: Modules whose docstring check is deferred (none: the run loop has moved into closedloop/).
MOVING_MODULES: frozenset[str] = frozenset()


def test_every_module_docstring_names_its_layer() -> None:
    import re

    wrong = []
    for name in GRAPH:
        if name in MOVING_MODULES:
            continue
        doc = ast.get_docstring(ast.parse(module_path(name).read_text())) or ""
        match = re.search(r"\blayer:\s*([a-z]+)", doc, re.IGNORECASE)
        expected = "package" if name == PACKAGE else layer_of(name)
        if match is None or match.group(1).lower() != expected:
            wrong.append(f"{name} (expected 'layer: {expected}', found {match.group(0) if match else 'none'!r})")
    assert not wrong, "; ".join(wrong)


def test_both_controllers_implement_the_whole_protocol() -> None:
    from qpbench_husky.controller.base import Controller
    from qpbench_husky.controller.stand import StandController
    from qpbench_husky.controller.walking import WalkingController

    stand = StandController()
    assert isinstance(stand, Controller) and not stand.solves_qp and stand.trace == {}
    assert WalkingController.solves_qp and isinstance(WalkingController.trace, property)
    for cls in (StandController, WalkingController):
        members = {"reset", "compute", "add_hook", "stats", "trace", "solves_qp"}
        assert members <= set(dir(cls)), cls
