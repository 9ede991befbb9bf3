"""The full report from small real results: every section and figure, real numbers, a
self-contained HTML file, the solver-facts table, and one-line errors for bad input."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import pandas as pd
import pytest
import qpsolvers

from qpbench_husky.adapters import ADAPTERS
from qpbench_husky.cli import main as cli_main
from qpbench_husky.report.build import SECTION_ANCHORS, write_report
from qpbench_husky.report.document import heading_slug
from qpbench_husky.report.facts import FACT_FIELDS, SOLVER_FACTS, facts_table
from report_support import report_inputs, write_closed_loop

FIGURES = ("runtime_ecdf", "performance_profile", "solve_time_trajectory", "accuracy_runtime_pareto",
           "closed_loop_beam", "closed_loop_push", "push_thrust_comparison", "max_push", "max_slowdown")


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, Path, Path]:
    replay, loop = report_inputs(tmp_path_factory)
    out = tmp_path_factory.mktemp("report")
    return out, write_report([replay, loop], out), replay, loop


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_every_section_and_figure_is_in_both_renderings(built) -> None:
    out, summary, _, _ = built
    assert summary["sections"] == list(SECTION_ANCHORS)
    assert summary["figures"] == list(FIGURES)
    md, page = (out / "report.md").read_text(), (out / "report.html").read_text()
    titles = re.findall(r"^## (.+)$", md, flags=re.M)[1:]  # after "Contents"
    assert len(titles) == len(SECTION_ANCHORS)
    for anchor, title in zip(SECTION_ANCHORS, titles):
        assert f'<a id="{anchor}"></a>' in md and f'<section id="{anchor}">' in page
        assert f"](#{heading_slug(title)})" in md and f'href="#{anchor}"' in page  # table of contents
    for name in FIGURES:
        width, height = _png_size((out / "figures" / f"{name}.png").read_bytes())
        assert width >= 500 and height >= 250
        assert f"(figures/{name}.png)" in md and f'id="fig-{name}"' in page
    # Every figure has a one-line caption saying what to read from it.
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", page)
    assert len(captions) == len(FIGURES) and all(c.startswith("Read ") and "\n" not in c for c in captions)
    assert page.count('src="data:image/png;base64,') == len(FIGURES)


def test_html_is_self_contained(built) -> None:
    page = (built[0] / "report.html").read_text()
    refs = re.findall(r"""(?:src|href)\s*=\s*["']?([^"'\s>]+)""", page)
    assert refs and all(r.startswith(("#", "data:image/png;base64,")) for r in refs)
    assert not re.search(r"https?://", page)
    assert "<script" not in page and "<link" not in page and "@import" not in page and "url(" not in page
    assert '<meta name="viewport" content="width=device-width' in page


def test_numbers_come_from_the_results(built) -> None:
    out, summary, replay_path, loop_path = built
    replay, loop = pd.read_parquet(replay_path), pd.read_parquet(loop_path)
    best = summary["pick"]
    assert best is not None and best["qualified"]
    cells = replay[(replay["solver"] == best["solver"]) & (replay["path"] == best["path"])
                   & (replay["mode"] == best["mode"]) & (replay["profile"] == best["profile"])]
    assert best["max_s"] == pytest.approx(cells["runtime_median_s"].max())
    # The pick sentence counts the instances actually solved.
    assert best["n_solved"] == int((cells["outcome"] == "solved").sum())
    md = (out / "report.md").read_text()
    assert f"{best['n_solved']} of {best['n_instances']} instances solved" in md
    # Closed-loop table: survival and the max push survived with thrust, read from the fixture rows.
    runs = loop[(loop["experiment"] == "run") & (loop["solver"] == "quadprog")]
    push = loop[(loop["experiment"] == "max_push") & loop["thrust"]]
    row = next(line for line in md.splitlines() if line.startswith("| quadprog ") and "%" not in line
               and line.count("|") > 12)
    assert f"| {round(100 * runs['survived'].mean(), 1)} " in row
    assert f"| {float(push['max_push_n'].iloc[0])} " in row


def test_failures_and_facts_sections(built) -> None:
    md = (built[0] / "report.md").read_text()
    failures = md.split('<a id="failures"></a>')[1].split('<a id="facts"></a>')[0]
    # the fall without thrust, named with its push force and run length
    assert "closed loop: fell" in failures and "push 15 N, 2 s, no thrust, seed 0" in failures
    facts = md.split('<a id="facts"></a>')[1]
    for solver in ("quadprog", "daqp", "osqp"):
        assert f"| {solver} " in facts
    assert "GPL-2.0-or-later (copyleft)" in facts and "qpsolvers 4.x" in facts


def test_replay_only_and_closed_loop_only_reports(built, tmp_path: Path) -> None:
    _, _, replay, loop = built
    only_replay = write_report([replay], tmp_path / "r")
    md = (tmp_path / "r" / "report.md").read_text()
    assert "No closed-loop results were given" in md and "closed_loop_beam" not in only_replay["figures"]
    only_loop = write_report([loop], tmp_path / "c")
    assert only_loop["pick"] is None and "closed_loop_push" in only_loop["figures"]
    assert "No replay results were given" in (tmp_path / "c" / "report.md").read_text()


def test_facts_table_sources_every_entry_and_matches_qpsolvers() -> None:
    for name in qpsolvers.available_solvers:
        assert name in SOLVER_FACTS, f"{name} is installed but has no facts entry"
    for facts in SOLVER_FACTS.values():
        assert set(FACT_FIELDS) <= set(facts.sources) and all(facts.sources[f] for f in FACT_FIELDS)
        assert facts.license_kind in ("permissive", "copyleft")
        # qpsolvers' own docstrings say which solvers ignore initvals; our adapters take none, and qpmad
        # only writes its primal argument (the bit-for-bit test of tests/test_replay_warmstart.py).
        module = Path(qpsolvers.__file__).parent / "solvers" / f"{facts.solver}_.py"
        ignores = (facts.solver in ADAPTERS or facts.solver == "pyqpmad"
                   or "This argument is not used by" in module.read_text().split("initvals :")[1][:200])
        assert facts.warm_start is not ignores, facts.solver
        if facts.platforms is not None:
            assert facts.sources.get("platforms"), facts.solver
        expected = "+".join(k for k, ok in (("dense", facts.solver in qpsolvers.dense_solvers),
                                            ("sparse", facts.solver in qpsolvers.sparse_solvers)) if ok)
        assert facts.matrices == expected, facts.solver
    assert list(facts_table(["daqp"])["solver"]) == ["daqp"]


def test_the_demo_campaign_file_is_the_built_in_one() -> None:
    from qpbench_husky.campaign import DEMO, demo_toml, load_campaign

    root = Path(__file__).resolve().parent.parent
    assert (root / "runners" / "demo.toml").read_text() == demo_toml()
    assert load_campaign(root / "runners" / "demo.toml") == DEMO
    assert DEMO.report_out == Path("out/demo") and "[[closed_loop]]" in demo_toml()


@pytest.mark.parametrize("case, message", [
    ("none", "no results files given"),
    ("wrong-kind", "results of kind 'instance-log'"),
    ("not-ours", "not a qpbench-husky results file"),
    ("missing", "no such results file"),
    ("md-out", "give a directory"),
    ("new-version", "results schema version 2 is not supported"),
])
def test_report_bad_input_is_one_line_and_exit_2(built, tmp_path: Path, capsys: pytest.CaptureFixture,
                                                 case: str, message: str) -> None:
    _, _, replay, _ = built
    out = tmp_path / "out"
    if case == "none":
        argv = ["report", "--out", str(out)]
    elif case == "wrong-kind":
        argv = ["report", str(write_closed_loop(tmp_path / "w.parquet", [{"a": 1}], kind="instance-log")),
                "--out", str(out)]
    elif case == "not-ours":
        pd.DataFrame({"a": [1]}).to_parquet(tmp_path / "n.parquet")
        argv = ["report", str(replay), str(tmp_path / "n.parquet"), "--out", str(out)]
    elif case == "missing":
        argv = ["report", str(tmp_path / "gone.parquet"), "--out", str(out)]
    elif case == "new-version":
        argv = ["report", str(write_closed_loop(tmp_path / "v.parquet", [{"a": 1}], schema_version=2)),
                "--out", str(out)]
    else:
        argv = ["report", str(replay), "--out", str(tmp_path / "report.md")]
    with pytest.raises(SystemExit) as code:
        cli_main.main(argv)
    assert code.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]
    assert not out.exists()  # nothing written when an input is bad


def test_report_command_prints_paths_and_the_pick(built, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    _, _, replay, loop = built
    with pytest.raises(SystemExit) as code:
        cli_main.main(["report", str(replay), str(loop), "--out", str(tmp_path / "r")])
    assert code.value.code == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"report: {tmp_path / 'r' / 'report.md'}, {tmp_path / 'r' / 'report.html'}"
    assert lines[1].startswith("pick: ") and "instances solved" in lines[1]


def test_measured_generated_c_facts_appear_when_the_codegen_work_is_present(built, tmp_path: Path) -> None:
    from qpbench_husky.report.build import build_document
    from qpbench_husky.report.inputs import load_results

    _, _, replay, _ = built
    res = load_results([replay])
    c_rows = res.replay[res.replay["path"] == "qpsolvers"].assign(
        path="codegen", c_solve_time_s=12e-6, code_size_bytes=40_000, data_size_bytes=9_000,
        allocates_after_setup=False)
    res.replay = pd.concat([res.replay, c_rows], ignore_index=True)
    doc, _ = build_document(res)
    facts = next(s for s in doc.sections if s.anchor == "facts")
    measured = facts.blocks[1].frame
    assert set(measured["solver"]) == set(c_rows["solver"]) and (measured["c_solve_max_us"] == 12.0).all()


def test_closed_loop_table_names_each_case_and_the_runs_the_pick_does_not_count(built) -> None:
    """The table names a fall's case with its parameters, counts the runs no configuration survived
    (marked *, not counted by the pick), and the pick's table says how many it left out."""
    from qpbench_husky.report.build import build_document
    from qpbench_husky.report.inputs import load_results

    _, _, replay, loop = built
    doc, summary = build_document(load_results([replay, loop]))
    table = next(s for s in doc.sections if s.anchor == "closed-loop").blocks[0].frame.set_index("solver")
    # quadprog ran the 15 N push with and without thrust; without, nobody could have survived it.
    assert table.loc["quadprog", "runs"] == 3 and table.loc["daqp", "runs"] == 1  # searches apart
    assert "push 15 N, 2 s, no thrust*" in table.loc["quadprog", "fell in"]
    assert table.loc["quadprog", "no solver up"] == 1 and table.loc["daqp", "no solver up"] == 0
    quadprog = next(e for e in summary["configurations"] if e["solver"] == "quadprog" and e["path"] == "qpsolvers")
    assert quadprog["loop_not_counted"] == 1 and "1 more where no solver kept it up" in quadprog["reason"]
    assert quadprog["loop_runs"] == 2 and quadprog["loop_survived"] == 2
