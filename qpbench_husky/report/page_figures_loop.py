"""Published-figure snippets of the closed-loop results (layer: report; see :mod:`.page_figures`).

Source: ``reports/closed_loop/results.parquet`` (``runners/closed_loop.toml`` then
``runners/closed_loop_margins.toml``). Counts are over the benchmark runs (``experiment == "run"``);
margins are the searches' medians over seeds.
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from ..closedloop.tables import case_label, decisive_cases
from .page_figures import display_name, display_names, provenance_note
from .published import Sources, snippet

__all__ = ["CLOSED_LOOP"]

CLOSED_LOOP = "reports/closed_loop/results.parquet"


def _loop(sources: Sources, file: str = CLOSED_LOOP) -> tuple[pd.DataFrame, pd.DataFrame, list[dict[str, Any]]]:
    df, sessions = sources.closed_loop(file)
    runs = df[df["experiment"] == "run"]
    return df, runs.assign(up=(runs["status"] == "ok") & runs["survived"].fillna(False).astype(bool)), sessions


def _g(value: float) -> str:
    return f"{value:.3g}"


def _margins(df: pd.DataFrame, experiment: str, column: str, **where: Any) -> pd.Series:
    """Median over seeds of a search's result per (solver, formulation)."""
    rows = df[(df["experiment"] == experiment) & (df["status"] == "ok")]
    for key, value in where.items():
        rows = rows[rows[key] == value]
    return rows.groupby(["solver", "formulation"])[column].median()


def _beam(runs: pd.DataFrame) -> pd.DataFrame:
    beam = runs[runs["scenario"] == "beam"]
    return beam.groupby(["formulation", "solver"]).agg(up=("up", "sum"), n=("up", "size"),
                                                       failures=("qp_failures", "mean"))


@snippet("closed_loop.beam_cell")
def beam_cell(sources: Sources, solver: str, file: str = CLOSED_LOOP) -> str:
    """A solver's 10 s beam walks (dense / sparse): seeds survived and failed solves per walk."""
    _, runs, _ = _loop(sources, file)
    beam = _beam(runs)
    cells = []
    for form in ("dense", "sparse"):
        if (form, solver) not in beam.index:
            cells.append("not run")
            continue
        r = beam.loc[(form, solver)]
        word = "survived" if r["up"] == r["n"] else "fell" if r["up"] == 0 else "survived"
        cells.append(f"{word} {int(r['up'] if word == 'survived' else r['n'])}/{int(r['n'])}, "
                     f"{r['failures']:.3g} QP failures per walk")
    return " / ".join(cells)


def _who_walks(runs: pd.DataFrame) -> str:
    beam = _beam(runs)
    seeds = int(beam["n"].max())
    label = case_label(runs[runs["scenario"] == "beam"].iloc[0])
    out = []
    for form in ("dense", "sparse"):
        part = beam.loc[form]
        fell = part[part["up"] < part["n"]]
        if fell.empty:
            out.append(f"in the {form} formulation every solver keeps the robot up on all {seeds} seeds")
        else:
            out.append(f"in the {form} formulation {display_names(fell.index)} "
                       f"{'fails' if len(fell) == 1 else 'fail'} ({', '.join(f'{display_name(s)} {int(r.up)}/{int(r.n)} seeds up, {r.failures:.3g} failed solves per walk' for s, r in fell.iterrows())}) "
                       f"and every other solver walks")
    text = "; ".join(out)
    return f"**Who keeps the robot up (latency off, {label}).** " + text[0].upper() + text[1:] + "."


def _push(df: pd.DataFrame, runs: pd.DataFrame) -> str:
    push = runs[runs["scenario"] == "push"]
    if push.empty:
        return ""
    label = case_label(push[push["thrust"]].iloc[0]).replace(", thrust", "")  # e.g. "push 15 N, 5 s"
    walking = _beam(runs)
    walks = {k for k, r in walking.iterrows() if r["up"] == r["n"]}
    with_t = push[push["thrust"]].groupby(["formulation", "solver"]).agg(up=("up", "sum"), n=("up", "size"),
                                                                          failures=("qp_failures", "mean"))
    exceptions = [(k, r) for k, r in with_t.iterrows() if k in walks and r["up"] < r["n"]]
    text = f"**Lateral push ({label} runs).** With the thrusters every configuration that walks the beam survives it on all seeds"
    if exceptions:
        text += " except " + ", ".join(f"{display_name(s)} {f} ({int(r.up)}/{int(r.n)}, {r.failures:.3g} failed "
                                       f"solves per walk)" for (f, s), r in exceptions)
    no_t = push[~push["thrust"].astype(bool)]
    text += (f". Without the thrusters {int(no_t['up'].sum())} of {len(no_t)} runs survive"
             if len(no_t) else "") + "."
    on = _margins(df, "max_push", "max_push_n", thrust=True).dropna()
    off = _margins(df, "max_push", "max_push_n", thrust=False).dropna()
    if len(on):
        common = on.mode().iloc[0]
        below = on[on < common].sort_values()
        text += (f" Largest push survived with thrust (0.5 N bisection): {_g(common)} N for "
                 f"{int((on == common).sum())} of {len(on)} configurations"
                 + (", " + ", ".join(f"{_g(v)} N {display_name(s)} {f}" for (s, f), v in below.items())
                    if len(below) else "")
                 + f"; without thrust: {'none survives even unpushed' if off.empty else ', '.join(f'{_g(v)} N' for v in off)}.")
    return text


def _accuracy(runs: pd.DataFrame) -> str:
    du0 = runs.groupby(["solver", "formulation"])["du0_max_n"].max().dropna()
    exact = sorted({s for (s, _), v in du0.items() if v < 1e-9})
    worst = du0.sort_values(ascending=False).head(6)
    return ("**Accuracy in the loop** (largest first-input error against the reference solve, N). "
            f"{display_names(exact)} apply the reference's first input to rounding (below 1e-9 N); the largest errors: "
            + ", ".join(f"{display_name(s)} {f} {_g(v)} N" for (s, f), v in worst.items()) + ".")


def _slowdown(df: pd.DataFrame) -> str:
    slow = _margins(df, "max_slowdown", "max_slowdown").dropna()
    if slow.empty:
        return ""
    parts = []
    for form in ("dense", "sparse"):
        if form in slow.index.get_level_values(1):
            s = slow.xs(form, level=1).sort_values(ascending=False)
            parts.append(f"{form}: " + ", ".join(f"{display_name(k)} {_g(v)}" for k, v in s.items()))
    text = ("**Where the solver decides survival under embedded latency** (measured latency = in-loop solve time "
            "here x S, an answer dropped on a missed 10 ms deadline). Max slowdown survived, " + "; ".join(parts) + ".")
    for case in decisive_cases(df):
        if case["formulation"] != "dense":
            continue
        up = [k.split(" (")[0] for k in sorted(case["survive"], key=lambda k: -case["margins"][k])]
        text += (f" On a CPU {case['slowdown']:.3g}x slower than this one the dense MPC keeps the robot on the beam "
                 f"with {display_names(up)} and loses it with the other {len(case['fall'])} solvers"
                 + (f" ({display_names([k.split(' (')[0] for k in case['no_margin']])} fell already at S = 1)"
                    if case["no_margin"] else "") + ".")
    return text


@snippet("closed_loop.findings")
def findings(sources: Sources, file: str = CLOSED_LOOP) -> str:
    """The closed-loop findings, one bullet per question."""
    df, runs, sessions = _loop(sources, file)
    bullets = [_who_walks(runs), _push(df, runs), _accuracy(runs), _slowdown(df)]
    head = (f"From {len(runs)} benchmark runs and {int((df['experiment'] != 'run').sum())} margin searches of "
            f"{runs['solver'].nunique()} solvers ({provenance_note(sessions)}):")
    return head + "\n\n" + "\n".join(f"- {b}" for b in bullets if b)


@snippet("closed_loop.survivors")
def survivors(sources: Sources, slowdown: str, formulation: str = "dense", file: str = CLOSED_LOOP) -> str:
    """The solvers whose max slowdown (median over seeds) is at least ``slowdown``, fastest margin first."""
    df, _, _ = _loop(sources, file)
    slow = _margins(df, "max_slowdown", "max_slowdown").dropna()
    s = slow.xs(formulation, level=1).sort_values(ascending=False)
    return display_names([k for k, v in s.items() if v >= float(slowdown)])


@snippet("closed_loop.summary")
def summary(sources: Sources, file: str = CLOSED_LOOP) -> str:
    """The closed-loop findings paragraph (docs/closed-loop.md): who walks, the push, and the max slowdowns."""
    df, runs, sessions = _loop(sources, file)
    return " ".join(b for b in (_who_walks(runs), _push(df, runs), _slowdown(df)) if b) + (
        f" ({len(runs)} runs and {int((df['experiment'] != 'run').sum())} searches, {provenance_note(sessions)}.)")
