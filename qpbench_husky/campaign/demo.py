"""The built-in demo campaign, ``qpbench-husky demo``'s main job (layer: campaign).

``runners/demo.toml`` is :func:`demo_toml` (a test checks it); :data:`DEMO` is its default form.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .parse import parse_campaign
from .spec import Campaign

__all__ = ["DEMO", "demo_toml", "demo_campaign", "DEMO_TARGET_LATENCY", "demo_target_missing"]


#: The demo's target step: DAQP's C build on the emulated Cortex-M4F (float32, its FPU) at 168 MHz.
DEMO_TARGET_LATENCY = "target:cortex-m4f@168MHz"


def demo_target_missing() -> str | None:
    """None when the demo's target step can run here, else one line saying how to make it run (the
    Debian packages of the missing tools, or the DAQP sources' fetch step)."""
    from ..codegen.daqp_source import daqp_sources_present
    from ..target.table import get_target
    from ..target.toolchain import check_tools, tools_for

    needed = set(tools_for(get_target(DEMO_TARGET_LATENCY.split(":")[1].split("@")[0])))
    missing = [s for s in check_tools() if s.tool.name in needed and not s.present]
    if missing:
        packages = " ".join(dict.fromkeys(s.tool.package for s in missing))
        return (f"demo: target step skipped (DAQP on an emulated Cortex-M4F in the loop): install the toolchain with "
                f"`sudo apt-get install -y {packages}`")
    if daqp_sources_present() is None:
        return "demo: target step skipped (DAQP on an emulated Cortex-M4F in the loop): fetch DAQP's C sources with " \
               "`qpbench-husky target fetch`"
    return None


def _toml_table(name: str, values: dict[str, Any]) -> str:
    """One ``[[name]]`` entry of a campaign file (strings, numbers, booleans, lists of strings)."""
    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return str(v)

    return f"[[{name}]]\n" + "".join(f"{k} = {value(v)}\n" for k, v in values.items())


def demo_toml(out_dir: str = "out/demo", quick: bool = False, duration_s: float | None = None,
              target: bool = True) -> str:
    """The main job's campaign as TOML (``runners/demo.toml`` is ``demo_toml()``): simulate a 1.5 s
    beam walk and a 1.5 s walk with a 15 N push (from t = 1.0 s) with quadprog, logging their 300 QPs;
    replay them across every installed solver (cold and warm, qpsolvers and native paths); run every
    solver in the closed loop (beam and push, thrust on and off, 3 s), the max-push bisection and the
    max-slowdown search for three solvers (the sizes were set for the whole job to stay within 8 min
    on a 2-core machine, 12 solvers replaying at about 60-105 cells per second there; with the 17
    solvers of the casadi extra the replay has 16,800 cells); with ``target``, the target step:
    DAQP's C build solving every MPC QP of a 3 s beam walk on the emulated Cortex-M4F at 168 MHz
    (:data:`DEMO_TARGET_LATENCY`), and its min-clock search; report into ``out_dir``. ``quick``:
    250 QPs, cold replays only, 2 s closed-loop runs, no bisections (about a minute on an idle
    machine). ``duration_s`` caps every run's length."""
    def dur(full: float, short: float) -> float:
        value = short if quick else full
        return value if duration_s is None else min(value, duration_s)

    modes = '["cold"]' if quick else '["cold", "warm"]'
    text = f"""# The main job, as `qpbench-husky demo` runs it (its built-in copy is qpbench_husky.campaign.demo_toml()):
# simulate the scenarios with quadprog and log every MPC QP, replay the QPs across every installed
# solver, run every solver in the closed loop, and write the report with the solver pick.
name = "demo"
description = "beam walk and push logged with quadprog, replayed across all solvers, closed loop across solvers, reported"

[[simulate]]
scenario = "beam"
log = "{out_dir}/beam-dense"
duration_s = {dur(1.5, 1.0)}

[[simulate]]
scenario = "push"
log = "{out_dir}/push-dense"
push_force_n = 15.0
duration_s = {dur(1.5, 1.5)}

[replay]
solvers = "all"
settings = ["default"]
modes = {modes}
paths = ["qpsolvers", "native"]
out = "{out_dir}/replay.parquet"

[[closed_loop]]
solvers = "all"
settings = ["default"]
formulations = ["dense"]
modes = ["cold"]
scenarios = ["beam", "push"]
thrust = ["on", "off"]
seeds = 1
push_force_n = 15.0
latency = "off"
duration_s = {dur(3.0, 2.0)}
workers = 2
out = "{out_dir}/closed_loop.parquet"
"""
    if not quick:  # the searches: max push, then max slowdown, for three solvers
        searches: dict[str, Any] = {"solvers": ["quadprog", "daqp", "proxqp"], "settings": ["default"],
                                    "formulations": ["dense"], "modes": ["cold"], "scenarios": []}
        text += "\n" + _toml_table("closed_loop", {
            **searches, "thrust": ["on", "off"], "seeds": 1, "max_push": True, "duration_s": dur(2.5, 2.0),
            "workers": 2, "out": f"{out_dir}/closed_loop.parquet"})
        text += "\n" + _toml_table("closed_loop", {
            **searches, "thrust": ["on"], "seeds": 1, "latency": "measured", "max_slowdown": True,
            "duration_s": dur(3.0, 2.0), "out": f"{out_dir}/closed_loop.parquet"})
    if target:
        text += "\n# The target step: DAQP as C on an emulated Cortex-M4F (float32) at 168 MHz, solving every MPC QP of\n" \
                "# the beam walk; the robot gets its answers after their counted cycles (processor in the loop).\n"
        text += _toml_table("closed_loop", {
            "solvers": ["daqp"], "scenarios": ["beam"], "seeds": 1, "latency": DEMO_TARGET_LATENCY,
            "min_clock": not quick, "duration_s": dur(3.0, 2.0), "workers": 2, "out": f"{out_dir}/closed_loop.parquet"})
    return text + f"""
[report]
out = "{out_dir}"
"""


def demo_campaign(out_dir: str | Path = "out/demo", quick: bool = False, duration_s: float | None = None,
                  target: bool = True) -> Campaign:
    """The main job's campaign writing into ``out_dir`` (see :func:`demo_toml`)."""
    return parse_campaign(demo_toml(str(out_dir), quick, duration_s, target), "built-in demo campaign")


#: ``qpbench-husky demo``: the default campaign (:func:`demo_toml`).
DEMO = demo_campaign()
