"""The public API exported by ``qpbench_husky``: importable, documented with numpydoc sections."""

from __future__ import annotations

import inspect

import pytest

import qpbench_husky

EXPORTED = [name for name in qpbench_husky.__all__ if name != "__version__"]


@pytest.mark.parametrize("name", EXPORTED)
def test_exported_name_resolves(name: str) -> None:
    assert getattr(qpbench_husky, name) is not None
    assert name in dir(qpbench_husky)


def test_all_lists_exactly_the_lazy_names() -> None:
    assert set(EXPORTED) == set(qpbench_husky._API)


def test_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        qpbench_husky.nope  # noqa: B018


@pytest.mark.parametrize("name", [n for n in EXPORTED if inspect.isfunction(getattr(qpbench_husky, n))])
def test_public_functions_have_numpydoc_sections(name: str) -> None:
    func = getattr(qpbench_husky, name)
    func = getattr(func, "__wrapped__", func)  # functools.cache
    doc = inspect.getdoc(func) or ""
    params = [p for p in inspect.signature(func).parameters.values() if p.kind is not p.VAR_KEYWORD]
    if params:
        assert "Parameters\n----------" in doc, name
        for p in params:
            assert p.name in doc.split("Parameters\n----------")[1], (name, p.name)
    assert "Returns\n-------" in doc, name


@pytest.mark.parametrize("name", [n for n in EXPORTED if inspect.isclass(getattr(qpbench_husky, n))])
def test_public_classes_are_documented(name: str) -> None:
    assert (inspect.getdoc(getattr(qpbench_husky, name)) or "").strip(), name
