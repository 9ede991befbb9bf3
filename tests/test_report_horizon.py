"""The report's horizon axis on a small real sweep (horizons 5 and 10; dense, sparse, partial:2): the
shapes, the solve-time curves, the fastest configuration per horizon, where dense stops paying, the
closed-loop quality per horizon, the pick's horizon and formulation filters, and the instruction counts
on the emulated target against the horizon."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from qpbench_husky.report import horizon as H
from qpbench_husky.report.build import write_report
from qpbench_husky.report.inputs import load_results
from qpbench_husky.report.pick import PickRules, instance_times_s, pick_configurations
from replay_support import run_cli
from report_support import HORIZON_SWEEP, horizon_inputs, report_inputs


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory):
    return load_results(list(horizon_inputs(tmp_path_factory)))


def test_shapes_group_by_formulation_block_size_and_horizon(sweep) -> None:
    shapes = H.shapes(sweep.replay)
    horizons, formulations, _ = HORIZON_SWEEP
    assert len(shapes) == len(horizons) * len(formulations)
    blocks = {(r.formulation, r.horizon): r.block_size for r in shapes.itertuples()}
    assert blocks == {**{("dense", h): h for h in horizons}, **{("sparse", h): 1 for h in horizons},
                      **{("partial:2", h): 2 for h in horizons}}
    # The replay rows carry the block size the log recorded.
    assert set(zip(sweep.replay["formulation"], sweep.replay["horizon"], sweep.replay["block_size"])) == \
        {(f, h, b) for (f, h), b in blocks.items()}
    variables = {(r.formulation, r.horizon): int(r.variables.split()[0]) for r in shapes.itertuples()}
    for h in horizons:  # the kept states make the QP larger; the dense one has inputs only
        assert variables[("dense", h)] < variables[("partial:2", h)] < variables[("sparse", h)]
        assert variables[("sparse", h)] - variables[("dense", h)] == 12 * h


def test_size_curves_and_leaders_follow_the_replayed_times(sweep) -> None:
    curves = H.size_curves(sweep.replay)
    replay = sweep.replay[sweep.replay["outcome"] != "invalid-input"]
    for row in curves.itertuples():
        cells = replay[(replay["solver"] == row.solver) & (replay["formulation"] == row.formulation)
                       & (replay["horizon"] == row.horizon) & (replay["path"] == row.path)]
        t = instance_times_s(cells[cells["outcome"].isin(["solved", "inaccurate"])]).to_numpy()
        assert row.median_s == pytest.approx(float(np.median(t)))
        assert row.complete == bool((cells["outcome"] == "solved").all())
    leaders = H.leaders(curves)
    assert list(leaders["horizon"]) == sorted(set(curves["horizon"]))
    for row in leaders.itertuples():
        done = curves[(curves["horizon"] == row.horizon) & curves["complete"]]
        best = done.loc[done["median_s"].idxmin()]
        assert row._2 == f"{best['solver']} {best['formulation']}"  # "fastest (median)"
    pays = H.dense_pays(curves)
    for row in pays.to_dict("records"):
        g = curves[(curves["solver"] == row["solver"]) & curves["complete"]]
        for key, cell in row.items():
            if key.startswith("H=") and isinstance(cell, str) and " vs " in cell:
                h, (ratio, _, form) = int(key[2:]), cell.split()
                dense = g[(g["formulation"] == "dense") & (g["horizon"] == h)]["median_s"].iloc[0]
                others = g[(g["formulation"] != "dense") & (g["horizon"] == h)]
                best = others.loc[others["median_s"].idxmin()]
                assert float(ratio) == pytest.approx(dense / best["median_s"], abs=0.006) and form == best["formulation"]


def test_closed_loop_quality_per_horizon(sweep) -> None:
    quality = H.closed_loop_quality(sweep.closed_loop)
    assert sorted(quality["horizon"]) == list(HORIZON_SWEEP[0])
    loop = sweep.closed_loop
    for row in quality.to_dict("records"):
        beam = loop[(loop["scenario"] == "beam") & (loop["horizon"] == row["horizon"]) & (loop["experiment"] == "run")]
        assert row["RMS lateral mm (beam)"] == pytest.approx(1e3 * float(beam["rms_lateral_m"].iloc[0]), abs=1e-3)
        push = loop[(loop["scenario"] == "push") & (loop["horizon"] == row["horizon"]) & (loop["experiment"] == "run")]
        assert row["peak thrust N (push)"] == pytest.approx(max(push["peak_thrust_n"].iloc[0]), abs=0.01)
        assert row["max push N (thrust)"] == (15.0 if push["survived"].iloc[0] else 0.0)
        assert row["p99 slowdown bound x"] > 0


def test_one_horizon_for_the_other_sections() -> None:
    df = pd.DataFrame({"horizon": [5, 10, 10, None], "x": [1, 2, 3, 4]})
    shown, horizon = H.at_one_horizon(df)
    assert horizon == 5 and list(shown["x"]) == [1, 4]
    shown, horizon = H.at_one_horizon(df[df["horizon"] != 5])
    assert horizon is None and len(shown) == 3  # one horizon (and unknown ones): everything


def test_report_has_the_horizon_section_and_figures(sweep, tmp_path_factory: pytest.TempPathFactory,
                                                    tmp_path: Path) -> None:
    summary = write_report([*report_inputs(tmp_path_factory), *horizon_inputs(tmp_path_factory)], tmp_path)
    assert "horizon" in summary["sections"]
    assert {"horizon_solve_time_vs_size", "horizon_closed_loop_quality"} <= set(summary["figures"])
    text = (tmp_path / "report.md").read_text()
    assert "## Horizon and condensing" in text and "Fastest configuration at each horizon" in text
    assert "the sections from \"Success rate\" to \"Closed loop\" show horizon 5" in text
    # The pick ranks across horizons: configurations of both horizons are judged.
    assert {e["horizon"] for e in summary["configurations"]} >= set(HORIZON_SWEEP[0])


def test_pick_filters_by_horizon_and_formulation(sweep) -> None:
    every = pick_configurations(sweep, PickRules())
    assert {e["horizon"] for e in every} == set(HORIZON_SWEEP[0])
    some = pick_configurations(sweep, PickRules(horizons=(10,), formulations=("partial:2", "sparse")))
    assert some and {(e["horizon"], e["formulation"]) for e in some} <= {(10, "partial:2"), (10, "sparse")}
    keys = {(e["solver"], e["path"], e["formulation"], e["horizon"]): e["qualified"] for e in every}
    assert all(keys[(e["solver"], e["path"], e["formulation"], e["horizon"])] == e["qualified"] for e in some)


def test_pick_cli_filters_and_refuses_what_the_results_do_not_hold(tmp_path_factory: pytest.TempPathFactory) -> None:
    replay, loop = horizon_inputs(tmp_path_factory)
    proc = run_cli("pick", str(replay), str(loop), "--horizon", "10", "--formulation", "dense", "--json")
    assert proc.returncode == 0, proc.stderr
    entries = json.loads(proc.stdout)["configurations"]
    assert entries and all(e["horizon"] == 10 and e["formulation"] == "dense" for e in entries)
    for args, message in ((("--horizon", "7"), "--horizon 7: no replay results of that horizon (they hold 10, 5)"),
                          (("--formulation", "partial:3"), "of that formulation"),
                          (("--formulation", "partial:x"), "block size B of partial:B"),
                          (("--horizon", "ten"), "a horizon is an integer")):
        proc = run_cli("pick", str(replay), *args)
        assert proc.returncode == 2 and message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, \
            proc.stderr


def test_target_counts_against_the_horizon(tmp_path_factory: pytest.TempPathFactory, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """Real target rows (DAQP on the emulated Cortex-M7) of the dense logs at both horizons: the
    section shows their instruction counts against the horizon, and the counts grow with it."""
    from qpbench_husky.codegen.daqp_source import CACHE_ENV, daqp_sources_present
    from qpbench_husky.target.toolchain import check_tools

    missing = [s.tool.name for s in check_tools() if not s.present]
    sources = daqp_sources_present()
    if missing or sources is None:
        pytest.skip(f"target path unavailable here: {', '.join(missing) or 'DAQP sources not fetched'}")
    cache = tmp_path / "cache"
    (cache / "sources").mkdir(parents=True)
    os.symlink(sources.parent, cache / "sources" / sources.parent.name)
    monkeypatch.setenv(CACHE_ENV, str(cache))
    replay, loop = horizon_inputs(tmp_path_factory)
    logs = sorted(str(p) for p in (replay.parent / "logs").iterdir() if p.name.startswith("beam-dense"))
    out = tmp_path / "target.parquet"
    proc = run_cli("replay", *logs, "--solvers", "daqp", "--paths", "target:cortex-m7", "--limit", "3",
                   "--out", str(out), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    counts = H.target_counts(load_results([out]).replay)
    assert list(counts["horizon"]) == list(HORIZON_SWEEP[0]) and (counts["solved"] == counts["QPs"]).all()
    assert counts["instructions median"].iloc[1] > counts["instructions median"].iloc[0]
    summary = write_report([replay, loop, out], tmp_path / "report")
    assert "horizon_target_instructions" in summary["figures"]
    assert "On the target: instructions per QP" in (tmp_path / "report" / "report.md").read_text()


def test_a_qp_too_large_for_the_firmware_is_refused_at_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A long horizon's QP can exceed the firmware's 1 MB frame buffer: the firmware says so without
    running the solver (no instruction count follows), and the session answers at once and goes on,
    instead of waiting out the QP's deadline (100 s)."""
    import time

    from qpbench_husky.codegen.daqp_source import CACHE_ENV, daqp_sources_present
    from qpbench_husky.log.synthetic import mpc_shaped_problem
    from qpbench_husky.target.build import built_image
    from qpbench_husky.target.session import EmulatorSession
    from qpbench_husky.target.table import load_targets
    from qpbench_husky.target.toolchain import check_tools

    sources = daqp_sources_present()
    if any(not s.present for s in check_tools()) or sources is None:
        pytest.skip("target path unavailable here")
    (tmp_path / "sources").mkdir()
    os.symlink(sources.parent, tmp_path / "sources" / sources.parent.name)
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    target = load_targets()["cortex-m7"]
    rng = np.random.default_rng(0)
    big, small = mpc_shaped_problem(rng, "dense", horizon=20), mpc_shaped_problem(rng, "dense", horizon=1)
    with EmulatorSession(built_image("daqp", target, "float64"), target) as session:
        started = time.monotonic()
        refused = session.solve(big)
        assert time.monotonic() - started < 10.0
        assert refused.outcome is None and refused.error == "firmware: too-large" and refused.instructions is None
        answered = session.solve(small)
        assert answered.outcome is None and answered.instructions and answered.instructions > 0


def test_the_findings_page_snippets_render_the_sweep_and_refuse_without_it(tmp_path_factory: pytest.TempPathFactory,
                                                                                  tmp_path: Path) -> None:
    """The horizon.* snippets of reports/horizon/README.md: from the small sweep's files they give the
    leaders, where dense stops paying, the walks and the pushes against the paper's 40 N; without the
    files they refuse, naming the file (a published figure needs its committed results)."""
    from qpbench_husky.report import pages  # noqa: F401  (registers the snippets)
    from qpbench_husky.report.published import Sources, render_page

    replay, loop = horizon_inputs(tmp_path_factory)
    names = ("sources", "shapes", "leaders", "dense_pays", "walks", "push", "quality", "target")
    args = {"sources": f"replay={replay} loop={loop}", "walks": f"file={loop}", "push": f"file={loop}",
            "quality": f"file={loop}"}
    text = "\n\n".join(f"<!-- figures:horizon.{n} {args.get(n, f'file={replay}')} -->\n<!-- /figures:horizon.{n} -->"
                       for n in names)
    page = render_page(text, tmp_path / "page.md", Sources(tmp_path))
    assert "logged QPs at horizons 5, 10 in 3 formulations" in page
    assert "fastest (median)" in page and "dense stops paying at" in page
    assert "the beam walk (2 runs) stayed up at H = 5, 10" in page
    assert "no horizon swept reaches the paper's 40 N" in page 
    from qpbench_husky.errors import InputError

    with pytest.raises(InputError, match="reports/horizon/replay.parquet: no such file"):  # a figure needs its file
        render_page("<!-- figures:horizon.leaders -->\n<!-- /figures:horizon.leaders -->", tmp_path / "p.md",
                    Sources(tmp_path))


def test_dense_stops_paying_where_it_is_slower_or_fails_not_where_nothing_solves() -> None:
    def curve(form: str, h: int, median_s: float, complete: bool = True) -> dict:
        return {"solver": "s", "path": "qpsolvers", "formulation": form, "block_size": 1, "horizon": h,
                "n_var": 10.0 * h, "instances": 3, "solved": 3 if complete else 0,
                "median_s": median_s if complete else None, "p99_s": median_s if complete else None,
                "complete": complete}

    slower = pd.DataFrame([curve("dense", 5, 1e-4), curve("sparse", 5, 2e-4),
                           curve("dense", 10, 3e-4), curve("sparse", 10, 2e-4)])
    assert H.dense_pays(slower).iloc[0]["dense stops paying at"] == "H=10"
    nothing = pd.DataFrame([curve("dense", 5, 1e-4), curve("sparse", 5, 2e-4),
                            curve("dense", 40, 1.0, complete=False), curve("sparse", 40, 1.0, complete=False)])
    row = H.dense_pays(nothing).iloc[0]
    assert row["H=40"] == "neither solves" and row["dense stops paying at"] == "-"
    fails = pd.DataFrame([curve("dense", 5, 1e-4, complete=False), curve("sparse", 5, 2e-4)])
    assert H.dense_pays(fails).iloc[0]["dense stops paying at"] == "H=5"
