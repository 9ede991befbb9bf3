"""Reports state where their numbers come from; a committed report refuses a changed tree unless
--allow-dirty, and reports anywhere else never refuse (make demo, tests)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from qpbench_husky.envinfo import git_commit
from qpbench_husky.errors import InputError
from qpbench_husky.report.provenance import REPO_ROOT, Provenance, check_publishable, provenance_of, published_dir

CLEAN, DIRTY = "a" * 40, "b" * 40 + "-dirty"


def test_the_sentence_names_both_commits_and_says_when_no_commit_reproduces_it() -> None:
    clean = Provenance((CLEAN,), CLEAN)
    assert not clean.dirty and clean.sentence() == (f"Results produced at commit `{CLEAN[:12]}`; report rendered at "
                                                    f"commit `{CLEAN[:12]}`.")
    for prov in (Provenance((CLEAN, DIRTY), CLEAN), Provenance((CLEAN,), DIRTY)):
        assert prov.dirty and prov.sentence().startswith("**Provenance: a tree with uncommitted changes**")
        assert "-dirty" in prov.sentence() and "--allow-dirty" not in prov.sentence()
    allowed = Provenance((DIRTY,), CLEAN, allow_dirty=True)
    assert "(written with `--allow-dirty`)" in allowed.sentence() and allowed.as_dict()["allow_dirty"]


def test_only_a_committed_report_of_a_dirty_tree_is_refused(tmp_path: Path) -> None:
    dirty = Provenance((DIRTY,), CLEAN)
    committed = REPO_ROOT / "reports" / "latest"
    assert published_dir(committed / "report.md") and not published_dir(tmp_path / "report.md")
    with pytest.raises(InputError, match="refusing to write a committed report .*bbbbbbbbbbbb-dirty.*--allow-dirty"):
        check_publishable(dirty, committed)
    check_publishable(dirty, tmp_path)  # anywhere else: labelled, not refused
    check_publishable(Provenance((DIRTY,), CLEAN, allow_dirty=True), committed)
    check_publishable(Provenance((CLEAN,), CLEAN), committed)
    with pytest.raises(InputError, match="rendering tree"):
        check_publishable(Provenance((CLEAN,), DIRTY), committed)


def test_provenance_of_sessions_reads_their_commits_and_this_tree() -> None:
    prov = provenance_of([{"environment": {"git_commit": CLEAN}}, {"environment": {"git_commit": CLEAN}}, {}])
    assert prov.results_commits == (CLEAN, "unknown") and prov.render_commit == git_commit(REPO_ROOT)


def test_a_change_under_reports_does_not_make_the_tree_dirty(tmp_path: Path) -> None:
    repo = tmp_path / "repo"
    (repo / "reports").mkdir(parents=True)
    (repo / "code.py").write_text("x = 1\n")
    (repo / "reports" / "r.md").write_text("old\n")
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "c"], check=True)
    assert not git_commit(repo).endswith("-dirty")
    (repo / "reports" / "r.md").write_text("regenerated\n")
    assert not git_commit(repo).endswith("-dirty")
    (repo / "code.py").write_text("x = 2\n")
    assert git_commit(repo).endswith("-dirty")


def test_a_report_of_dirty_results_says_so(tmp_path: Path) -> None:
    """End to end through the report builder: results recorded as dirty, rendered outside reports/."""
    import pandas as pd

    from qpbench_husky.report.build import build_document
    from qpbench_husky.report.inputs import ResultsSet

    results = ResultsSet(replay=pd.DataFrame(), closed_loop=pd.DataFrame(),
                         sessions=[("r.parquet", {"environment": {"git_commit": DIRTY}})])
    doc, summary = build_document(results)
    env = next(s for s in doc.sections if s.anchor == "environment")
    assert any("uncommitted changes" in getattr(b, "text", "") for b in env.blocks)
    assert summary["provenance"]["dirty"] and summary["provenance"]["results_commits"] == [DIRTY]
