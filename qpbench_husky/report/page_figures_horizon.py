"""Published-figure snippets of the horizon sweep (layer: report; see :mod:`.page_figures`).

Sources: ``reports/horizon/replay.parquet`` and ``reports/horizon/closed_loop.parquet``
(``qpbench-husky campaign runners/horizon_sweep.toml``). The analyses are the report section's
(:mod:`.horizon`), so the page and ``reports/horizon/report.md`` say the same.

Until the sweep's results are committed, each snippet says that it has not been run and how to run it
(no figure is shown); ``scripts/published_figures.py`` fills the snippets in once they are.
"""

from __future__ import annotations

import pandas as pd

from . import horizon as H
from .page_figures import display_name, display_names, provenance_note
from .published import Sources, snippet

__all__ = ["HORIZON_REPLAY", "HORIZON_LOOP", "PAPER_MAX_PUSH_N"]

HORIZON_REPLAY = "reports/horizon/replay.parquet"
HORIZON_LOOP = "reports/horizon/closed_loop.parquet"
#: The paper's claim: the thrusters let the robot survive a 40 N lateral push.
PAPER_MAX_PUSH_N = 40.0
def _table(df: pd.DataFrame) -> str:
    return str(df.to_markdown(index=False))


def _curves(sources: Sources, file: str) -> pd.DataFrame:
    df, _ = sources.replay(file)
    return H.size_curves(df)


def _quality(sources: Sources, file: str) -> pd.DataFrame:
    df, _ = sources.closed_loop(file)
    return H.closed_loop_quality(df)


@snippet("horizon.sources")
def sources_note(sources: Sources, replay: str = HORIZON_REPLAY, loop: str = HORIZON_LOOP) -> str:
    """What the findings are measured on: QPs, solvers, shapes, runs, and the commits."""
    df, sessions = sources.replay(replay)
    runs, loop_sessions = sources.closed_loop(loop)
    shapes = H.shapes(df)
    return (f"{df.groupby(['dataset', 'instance_id']).ngroups} logged QPs at horizons "
            f"{', '.join(str(h) for h in H.horizons_of(df))} in {shapes['formulation'].nunique()} formulations, "
            f"replayed by {df['solver'].nunique()} solvers ({len(df)} cells), and "
            f"{int((runs['experiment'] == 'run').sum())} closed-loop runs with "
            f"{int((runs['experiment'] != 'run').sum())} margin searches "
            f"({provenance_note(sessions + loop_sessions)})")


@snippet("horizon.shapes")
def shapes_table(sources: Sources, file: str = HORIZON_REPLAY) -> str:
    """The QPs' sizes per (formulation, block size, horizon)."""
    df, _ = sources.replay(file)
    return _table(H.shapes(df))


@snippet("horizon.leaders")
def leaders_table(sources: Sources, file: str = HORIZON_REPLAY) -> str:
    """The fastest configuration at each horizon and where the ranking turns."""
    lead = H.leaders(_curves(sources, file))
    if lead.empty:
        return "No configuration solved every replayed QP of any horizon."
    turns = [c for c in lead["crossover"] if c != "-"]
    said = ("The fastest configuration is the same at every horizon." if not turns else
            "The ranking turns: " + "; ".join(f"at H = {h}, {c}" for h, c in zip(lead["horizon"], lead["crossover"])
                                              if c != "-") + ".")
    return _table(lead) + "\n\n" + said


@snippet("horizon.dense_pays")
def dense_pays_table(sources: Sources, file: str = HORIZON_REPLAY) -> str:
    """Per solver, dense time over its best other formulation's and where dense stops paying."""
    pays = H.dense_pays(_curves(sources, file))
    if pays.empty:
        return "No solver was replayed in the dense and another formulation."
    never = pays[pays["dense stops paying at"] == "-"]["solver"]
    said = (f"Dense pays at every horizon where some formulation solved every QP for {display_names(never)}."
            if len(never) else "Dense stops paying within the sweep for every solver replayed in both.")
    return _table(pays.assign(solver=pays["solver"].map(display_name))) + "\n\n" + said


@snippet("horizon.quality")
def quality_table(sources: Sources, file: str = HORIZON_LOOP) -> str:
    """Closed-loop quality per (solver, formulation, horizon)."""
    quality = _quality(sources, file)
    return _table(quality) if not quality.empty else "The closed-loop results hold no runs."


def _push_by_horizon(quality: pd.DataFrame) -> dict[int, float]:
    """The smallest max push survived with thrust over the configurations of each horizon."""
    rows = quality.dropna(subset=["max push N (thrust)"])
    return {int(h): float(g["max push N (thrust)"].min()) for h, g in rows.groupby("horizon")}


@snippet("horizon.push")
def push_sentence(sources: Sources, file: str = HORIZON_LOOP) -> str:
    """The largest push survived with thrust against the horizon, set against the paper's 40 N."""
    pushes = _push_by_horizon(_quality(sources, file))
    if not pushes:
        return "The closed-loop results hold no max-push search."
    cells = ", ".join(f"{v:g} N at H = {h}" for h, v in sorted(pushes.items()))
    best = max(pushes.values())
    verdict = ("no horizon swept reaches the paper's 40 N" if best < PAPER_MAX_PUSH_N
               else "a horizon swept reaches the paper's 40 N")
    return f"the largest lateral push survived with thrust is {cells}: {verdict}"


@snippet("horizon.walks")
def walks_sentence(sources: Sources, file: str = HORIZON_LOOP) -> str:
    """Per walk (the beam, each push force), the horizons at which every run stayed up and those at
    which one fell, with the paper's weights and no terminal cost."""
    df, _ = sources.closed_loop(file)
    runs = df[(df["experiment"] == "run") & (df["latency"] == "off")]
    up = (runs["status"] == "ok") & runs["survived"].fillna(False).astype(bool)
    walk = runs["scenario"] + runs["push_force_n"].map(lambda f: "" if pd.isna(f) else f" {f:g} N")
    parts = []
    for name in sorted(walk.unique()):
        mine = walk == name
        fell = sorted({int(h) for h in runs.loc[mine & ~up, "horizon"]})
        stayed = sorted({int(h) for h in runs.loc[mine, "horizon"]} - set(fell))
        label = "the beam walk" if name == "beam" else f"the {name.split(' ', 1)[1]} push" if " " in name else name
        text = f"{label} ({int(mine.sum())} runs)" + (f" stayed up at H = {', '.join(map(str, stayed))}" if stayed else "")
        parts.append(text + (f"{' and' if stayed else ''} fell at H = {', '.join(map(str, fell))}" if fell else ""))
    return "; ".join(parts) if parts else "the closed-loop results hold no runs"


@snippet("horizon.target")
def target_table(sources: Sources, file: str = HORIZON_REPLAY) -> str:
    """Instructions per QP on the target against the horizon."""
    df, _ = sources.replay(file)
    counts = H.target_counts(df)
    if counts.empty:
        return "The replay results hold no target rows."
    return _table(counts)

