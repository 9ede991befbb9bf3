"""Reading a campaign file: TOML to a checked :class:`~.spec.Campaign` (layer: campaign).

The format is the package's (:mod:`qpbench_husky.campaign`); every value is type-checked here (a key of
the wrong type or an unknown key is one line naming the file, the section and the key).
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import InputError
from .checks import check_distinct_logs
from .spec import (
    CLOSED_LOOP_TYPES,
    REPLAY_TUNING_TYPES,
    REPLAY_TYPES,
    RUN_OPTION_KEYS,
    SECTIONS,
    SIMULATE_TYPES,
    STRING,
    SWEEP_TYPES,
    TOP_TYPES,
    Campaign,
    ClosedLoopSection,
    SimulateStep,
    check_types,
)

__all__ = ["load_campaign", "parse_campaign", "strings"]


def strings(value: Any, key: str, source: str) -> tuple[str, ...]:
    """``value`` as a tuple of strings (a string or a list of them), else :class:`InputError` naming ``key``."""
    if isinstance(value, str):
        return (value,)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise InputError(f"{source}: {key} must be a string or a list of strings")
    return tuple(value)


def load_campaign(path: Path, horizons: Sequence[int] | None = None) -> Campaign:
    """Parse and check a campaign file; :class:`InputError` names the file and the problem.
    ``horizons`` replaces every ``horizons`` list of the file (see the module docstring)."""
    from ..output import special_file

    path = Path(path)
    special = special_file(path)
    if special is not None:
        raise InputError(f"{path}: not a campaign file: it is {special}")
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot read campaign ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text file (byte {exc.object[exc.start]:#04x} at offset "
                         f"{exc.start}); a campaign is TOML") from None
    return parse_campaign(text, str(path), horizons)


def _override_horizons(data: dict[str, Any], horizons: Sequence[int], src: str) -> None:
    """Put ``horizons`` in place of every ``horizons`` list of the campaign's entries."""
    entries = [e for key in ("simulate", "closed_loop") if isinstance(data.get(key), list)
               for e in data[key] if isinstance(e, dict) and "horizons" in e]
    if not entries:
        raise InputError(f"{src}: --horizons: no [[simulate]] or [[closed_loop]] entry of this campaign sweeps "
                         "horizons (a horizons list)")
    for entry in entries:
        entry["horizons"] = list(horizons)


def _simulate_steps(sim: dict[str, Any], src: str) -> list[SimulateStep]:
    """The logged runs of one [[simulate]] entry: one, or one per (formulation, horizon) of its lists."""
    options = {k: v for k, v in sim.items() if k in RUN_OPTION_KEYS}
    if not set(SWEEP_TYPES) & set(sim):
        return [SimulateStep(sim["scenario"], Path(sim["log"]), options)]
    from ..closedloop.benchmark import check_horizons

    for single, many in (("formulation", "formulations"), ("horizon", "horizons")):
        if single in sim and many in sim:
            raise InputError(f"{src}: give {single} or {many}, not both")
    formulations = strings(sim.get("formulations", options.get("formulation", "dense")), "formulations", src)
    horizons = sim.get("horizons", options.get("horizon", 5))
    horizons = check_horizons(horizons if isinstance(horizons, list) else [horizons], f"{src}: horizons")
    # The log is a folder of datasets, one per combination, named by it (':' is no part of a name).
    return [SimulateStep(sim["scenario"], Path(sim["log"]) / f"{sim['scenario']}-{f.replace(':', '')}-h{h}",
                         {**options, "formulation": f, "horizon": h}) for h in horizons for f in formulations]


def parse_campaign(text: str, source: str, horizons: Sequence[int] | None = None) -> Campaign:
    """Parse and check a campaign's TOML text; errors name ``source``. ``horizons`` replaces every
    ``horizons`` list of the campaign (a short trial of a horizon sweep)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: not valid TOML ({exc})") from None
    src = source
    if horizons is not None:
        _override_horizons(data, horizons, src)
    if not isinstance(data.get("name"), str):
        raise InputError(f"{src}: a campaign needs a name")
    check_types({k: v for k, v in data.items() if k not in SECTIONS}, TOP_TYPES, src)
    closed = []
    sections = data.get("closed_loop", [])
    if not isinstance(sections, list):
        raise InputError(f"{src}: closed_loop must be an array of tables ([[closed_loop]])")
    for i, sec in enumerate(sections):
        if not isinstance(sec, dict) or not isinstance(sec.get("out"), str):
            raise InputError(f"{src}: [[closed_loop]] entry {i + 1} needs an out path")
        check_types(sec, {**CLOSED_LOOP_TYPES, "out": STRING}, f"{src}: [[closed_loop]] entry {i + 1}")
        closed.append(ClosedLoopSection(Path(sec["out"]), {k: v for k, v in sec.items() if k != "out"}))
    replay = data.get("replay")
    if replay is None and closed:
        replay = {}
    elif not isinstance(replay, dict) or not isinstance(replay.get("out"), str):
        raise InputError(f"{src}: a campaign needs a [replay] table with an out path, or [[closed_loop]] sections")
    check_types(replay, REPLAY_TYPES, f"{src}: [replay]")
    steps = []
    simulate = data.get("simulate", [])
    if not isinstance(simulate, list):
        raise InputError(f"{src}: simulate must be an array of tables ([[simulate]])")
    for i, sim in enumerate(simulate):
        if not isinstance(sim, dict) or not isinstance(sim.get("scenario"), str) or not isinstance(sim.get("log"), str):
            raise InputError(f"{src}: [[simulate]] entry {i + 1} needs a scenario and a log path")
        check_types(sim, SIMULATE_TYPES, f"{src}: [[simulate]] entry {i + 1}")
        steps += _simulate_steps(sim, f"{src}: [[simulate]] entry {i + 1}")
    check_distinct_logs(steps, src)
    report = data.get("report", {})
    if not isinstance(report, dict):
        raise InputError(f"{src}: report must be a table ([report])")
    check_types(report, {"out": STRING}, f"{src}: [report]")
    if str(report.get("out", "")).endswith(".md") and "out" not in replay:
        raise InputError(f"{src}: a .md [report] out needs a [replay] section; give a directory")
    solvers = replay.get("solvers", "all")
    return Campaign(
        name=data["name"], description=str(data.get("description", "")),
        replay_out=Path(replay["out"]) if "out" in replay else None, closed_loop=tuple(closed),
        simulate=tuple(steps), datasets=tuple(Path(d) for d in strings(replay.get("datasets", []), "datasets", src)),
        solvers="all" if solvers == "all" else strings(solvers, "solvers", src),
        settings=strings(replay.get("settings", ["default"]), "settings", src),
        modes=strings(replay.get("modes", ["cold"]), "modes", src),
        paths=strings(replay.get("paths", ["qpsolvers"]), "paths", src),
        replay_tuning=_replay_tuning(replay, src),
        report_out=Path(report["out"]) if isinstance(report.get("out"), str) else None)


def _replay_tuning(replay: dict[str, Any], src: str) -> dict[str, Any]:
    """The [replay] section's every / repeats / timeout_s, each checked (one line naming the key)."""
    tuning = {k: replay[k] for k in REPLAY_TUNING_TYPES if k in replay}
    for key in ("every", "repeats"):
        if key in tuning and tuning[key] < 1:
            raise InputError(f"{src}: [replay] {key} must be >= 1, got {tuning[key]}")
    if tuning.get("prefer_native") and not {"qpsolvers", "native"} <= set(strings(replay.get("paths", []), "paths", src)):
        raise InputError(f"{src}: [replay] prefer_native needs paths with both qpsolvers and native")
    if "timeout_s" in tuning and not 0 < tuning["timeout_s"] <= 3600:
        raise InputError(f"{src}: [replay] timeout_s must be a positive number of seconds (at most 3600), "
                         f"got {tuning['timeout_s']}")
    return tuning
