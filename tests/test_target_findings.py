"""reports/target/README.md: every generated block matches what scripts/target_findings.py computes
from the committed results (the findings' numbers come from those files, through that script)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "reports" / "target" / "results"


def _script():  # noqa: ANN202
    spec = importlib.util.spec_from_file_location("target_findings", ROOT / "scripts" / "target_findings.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(not (RESULTS / "replay.parquet").exists(), reason="the target campaign's results are not committed")
def test_the_findings_blocks_are_the_committed_results() -> None:
    script = _script()
    readme = (ROOT / "reports" / "target" / "README.md").read_text()
    generated = script.blocks(RESULTS)
    assert set(generated) <= {m.group("name") for m in script.BLOCK.finditer(readme)}
    new, changed = script.render(readme, generated)
    assert not changed, f"blocks {changed} differ: run python scripts/target_findings.py"
    assert new == readme


def test_the_blocks_are_rewritten_between_their_markers_only() -> None:
    script = _script()
    text = "intro 1\n<!-- figures:a -->\nold\n<!-- /figures:a -->\nmiddle\n<!-- figures:b -->\n<!-- /figures:b -->\n"
    new, changed = script.render(text, {"a": "| x |\n|---|\n| 2 |", "c": "unused"})
    assert changed == ["a"] and new.startswith("intro 1\n<!-- figures:a -->\n| x |") and "middle" in new
    assert "<!-- figures:b -->\n<!-- /figures:b -->" in new and "old" not in new
