"""Every published figure (README, docs/, reports/*/README.md: any page with markers) is what its
committed results file gives, and the marker mechanism rejects what it cannot render."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from qpbench_husky.errors import InputError
from qpbench_husky.report import published
from qpbench_husky.report.pages import check_pages
from qpbench_husky.report.published import Sources, pages_of, render_page, snippet

REPO = Path(__file__).resolve().parent.parent


def test_every_published_figure_matches_its_committed_file() -> None:
    """Regenerates every snippet of every page from the committed files; a page that differs names
    its snippets (run scripts/published_figures.py and commit the result, or fix the source)."""
    pages = pages_of(REPO)
    assert REPO / "README.md" in pages and REPO / "reports" / "closed_loop" / "README.md" in pages
    diffs = check_pages(REPO)
    assert not diffs, "; ".join(f"{d.path.relative_to(REPO)}: {', '.join(d.changed_snippets())}" for d in diffs)


@pytest.fixture
def tmp_snippets(monkeypatch: pytest.MonkeyPatch) -> dict[str, object]:
    registry = dict(published.SNIPPETS)
    monkeypatch.setattr(published, "SNIPPETS", registry)

    @snippet("test.answer")
    def answer(sources: Sources, scale: str = "1") -> str:
        return f"{42 * float(scale):g}"

    @snippet("test.link")
    def link(sources: Sources) -> str:
        return f"[shipped]({sources.link('reports/replay/shipped.md')})"

    return registry


def test_inline_and_block_snippets_are_rewritten_and_text_outside_is_kept(tmp_snippets, tmp_path: Path) -> None:
    page = tmp_path / "docs" / "guide.md"
    page.parent.mkdir()
    text = ("Hand-written 7 stays. The answer is <!-- figures:test.answer scale=2 -->old<!-- /figures:test.answer -->."
            "\n<!-- figures:test.answer -->\nstale\nlines\n<!-- /figures:test.answer -->\nend\n")
    out = render_page(text, page, Sources(REPO))
    assert out == ("Hand-written 7 stays. The answer is <!-- figures:test.answer scale=2 -->84<!-- /figures:test.answer -->."
                   "\n<!-- figures:test.answer -->\n42\n<!-- /figures:test.answer -->\nend\n")
    assert render_page(out, page, Sources(REPO)) == out  # regenerating again changes nothing
    # A marker written as an example in code is text, not a marker.
    example = "Write `<!-- figures:NAME -->` and\n```\n<!-- figures:test.answer -->x\n```\n"
    assert render_page(example, page, Sources(REPO)) == example
    # A link is written relative to the page, wherever it lives.
    linked = render_page("<!-- figures:test.link -->x<!-- /figures:test.link -->", page, Sources(REPO))
    assert (page.parent / linked.split("](")[1].split(")")[0]).resolve() == (REPO / "reports/replay/shipped.md")


@pytest.mark.parametrize(("text", "message"), [
    ("a <!-- figures:test.nosuch -->1<!-- /figures:test.nosuch -->", "unknown snippet 'test.nosuch'"),
    ("line\n<!-- figures:test.answer -->1 and no end", "page.md:2: marker figures:test.answer is not closed"),
    ("<!-- figures:test.answer -->1<!-- figures:test.answer -->2<!-- /figures:test.answer -->", "is not closed"),
    ("1<!-- /figures:test.answer -->", "closing marker <!-- /figures:test.answer --> without its opening"),
    ("<!-- figures:test.answer bad=1 -->1<!-- /figures:test.answer -->", "unexpected keyword argument 'bad'"),
    ("<!-- figures:json.value file=reports/none.json key=a -->1<!-- /figures:json.value -->",
     "reports/none.json: no such file"),
    ("<!-- figures:json.value file=reports/paper_reproduction.json key=beam_with_thrust/nosuch -->1"
     "<!-- /figures:json.value -->", "missing 'nosuch'"),
])
def test_what_cannot_be_rendered_is_one_error_naming_the_page(tmp_snippets, text: str, message: str) -> None:
    with pytest.raises(InputError, match="page.md") as err:
        render_page(text, Path("page.md"), Sources(REPO))
    assert message in str(err.value)


def test_json_value_reads_a_number_at_a_path(tmp_path: Path) -> None:
    (tmp_path / "r.json").write_text(json.dumps({"a": {"b": [1.5, 4.25, 2.0]}, "s": "text"}))
    src = Sources(tmp_path)
    fn = published.SNIPPETS["json.value"]
    assert fn(src, file="r.json", key="a/b/1") == "4.25"
    assert fn(src, file="r.json", key="a/b", op="max", scale="1000", fmt=".0f") == "4250"
    with pytest.raises(InputError, match="not a number"):
        fn(src, file="r.json", key="s")
    assert src.read == ["r.json"]


def test_the_script_checks_and_rewrites(tmp_path: Path) -> None:
    page = tmp_path / "p.md"
    page.write_text("<!-- figures:json.value file=reports/paper_reproduction.json "
                    "key=largest_push_survived_with_thrust_n_path_0.03m -->0<!-- /figures:json.value -->\n")
    script = [sys.executable, str(REPO / "scripts" / "published_figures.py")]
    check = subprocess.run([*script, "--check", str(page)], capture_output=True, text=True)
    assert check.returncode == 1 and "differs: json.value" in check.stdout and page.read_text().count(">0<") == 1
    write = subprocess.run([*script, str(page)], capture_output=True, text=True)
    value = json.loads((REPO / "reports" / "paper_reproduction.json").read_text())[
        "largest_push_survived_with_thrust_n_path_0.03m"]
    assert write.returncode == 0 and f">{value:g}<" in page.read_text()
    assert subprocess.run([*script, "--check", str(page)], capture_output=True).returncode == 0
    page.write_text("<!-- figures:nosuch -->0<!-- /figures:nosuch -->")
    bad = subprocess.run([*script, "--check", str(page)], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "unknown snippet 'nosuch'" in bad.stderr
