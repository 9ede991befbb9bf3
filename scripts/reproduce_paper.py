"""Reproduce the paper's section-V findings with our model and write the honest figures.

Runs (quadprog, dense, horizon 5, 100 Hz MPC, 1 kHz sim):
  1. beam walk 10 s with and without thrust;
  2. push: 40 N lateral push from 1.0 s to 1.5 s, with and without thrust;
  3. bisection of the largest push survived, with and without thrust (0..40 N, to 0.5 N), on the
     default 0.1 m path (touchdowns within +-0.03 m) and on a path whose foot centres may reach its
     edges (+-0.05 m), where the robot also walks without thrust;
  4. for the largest survived push with thrust: which thruster pair works first and how hard.
Writes reports/paper_reproduction.json, reports/paper_reproduction.md and the figures in
reports/figures/. Usage: python scripts/reproduce_paper.py [--out reports] [--tol 0.5]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from qpbench_husky.closedloop.runner import RunResult, run_scenario  # noqa: E402
from qpbench_husky.closedloop.scenarios import RunOptions  # noqa: E402
from qpbench_husky.controller.mpc_qp import pyramid_friction_ratio
from qpbench_husky.report.plots import plot_push_comparison, plot_run  # noqa: E402

PAPER_THRUST_BOUND_N = 7.0
MU = 0.6


def _beam_figures(result: RunResult) -> dict:
    s, tr = result.summary, result.trace
    thrust = tr["thrust_n"]
    u0 = tr.get("controller/u0")
    ratio = pyramid_friction_ratio(u0, tr["controller/contact"].astype(bool)) if u0 is not None else None
    return {
        "survived": s["survived"], "t_fail_s": s["t_fail_s"], "distance_m": round(float(tr["base_pos_m"][-1, 0]), 3),
        "rms_lateral_m": s["rms_lateral_m"], "rms_height_err_m": s["rms_height_err_m"],
        "max_abs_roll_rad": s["max_abs_roll_rad"], "peak_thrust_n": s["peak_thrust_n"],
        "thrust_p99_n": round(float(np.percentile(thrust, 99)), 2) if thrust.size else None,
        "fraction_samples_thrust_le_7n": round(float(np.mean(thrust.max(axis=1) <= PAPER_THRUST_BOUND_N)), 4)
        if thrust.size else None,
        "max_mpc_friction_ratio": None if ratio is None else round(float(np.nanmax(ratio)), 4),
        "max_sim_friction_ratio": s["max_friction_ratio"], "qp_failures": s["qp_failures"],
        "wall_s": s["wall_s"], "real_time_factor": s["real_time_factor"],
    }


def _push(force_n: float, thrust: bool, path_half_width_m: float | None = None) -> RunResult:
    return run_scenario(RunOptions("push", thrust=thrust, push_force_n=force_n,
                                   path_half_width_m=path_half_width_m))


def _largest_survived_push(thrust: bool, hi_n: float, tol_n: float,
                           path_half_width_m: float | None) -> tuple[float | None, list[dict]]:
    """Bisection on the push force; assumes survival is monotone in the force (every probe is
    recorded so the assumption can be checked). None if even an unpushed walk falls."""
    s0 = _push(0.0, thrust, path_half_width_m).summary
    probes = [{"force_n": 0.0, "survived": s0["survived"], "t_fail_s": s0["t_fail_s"]}]
    if not s0["survived"]:
        return None, probes
    lo, hi = 0.0, hi_n
    if _push(hi, thrust, path_half_width_m).summary["survived"]:
        return hi, probes + [{"force_n": hi, "survived": True}]
    while hi - lo > tol_n:
        mid = 0.5 * (lo + hi)
        s = _push(mid, thrust, path_half_width_m).summary
        probes.append({"force_n": round(mid, 3), "survived": s["survived"], "t_fail_s": s["t_fail_s"]})
        lo, hi = (mid, hi) if s["survived"] else (lo, mid)
    return lo, probes


def _active_interval(t: np.ndarray, level: np.ndarray, threshold: float) -> list[float] | None:
    """[first, last] time at which ``level`` exceeds ``threshold``; None if never."""
    idx = np.flatnonzero(level > threshold)
    return None if idx.size == 0 else [round(float(t[idx[0]]), 3), round(float(t[idx[-1]]), 3)]


def _thruster_pairs(result: RunResult, start_s: float) -> dict:
    """When the right pair (FR, RR) and the left pair (FL, RL) work, and how hard, after the
    push starts. A pair is "active" while its mean thrust exceeds 5 N (a quarter of the limit)."""
    t, thrust = result.trace["t_s"], result.trace["thrust_n"]
    after = t >= start_s
    right, left = thrust[:, [1, 3]].mean(axis=1), thrust[:, [0, 2]].mean(axis=1)
    last = t >= t[-1] - 0.5
    roll, lateral = result.trace["rpy_rad"][:, 0], result.trace["base_pos_m"][:, 1]
    return {
        # Re-stabilised: over the run's last 0.5 s, |roll| < 0.05 rad and |y| < 0.02 m.
        "restabilised": bool(np.all(np.abs(roll[last]) < 0.05) and np.all(np.abs(lateral[last]) < 0.02)),
        "final_roll_rad": round(float(roll[-1]), 3), "final_lateral_m": round(float(lateral[-1]), 3),
        "right_pair_active_s": _active_interval(t[after], right[after], 5.0),
        "left_pair_active_s": _active_interval(t[after], left[after], 5.0),
        "right_pair_peak_n": round(float(right[after].max()), 2),
        "right_pair_peak_t_s": round(float(t[after][np.argmax(right[after])]), 3),
        "left_pair_peak_n": round(float(left[after].max()), 2),
        "left_pair_peak_t_s": round(float(t[after][np.argmax(left[after])]), 3),
        "max_single_thruster_n": round(float(thrust[after].max()), 2),
    }


def _roll_budget() -> dict:
    """Thruster height below the CoM and the ground's roll-torque budget at the narrow stance."""
    from qpbench_husky.closedloop.scenarios_walking import NARROW_FOOT_HALF_WIDTH_M
    from qpbench_husky.robot import DEFAULT_PARAMS, Kinematics

    kin = Kinematics()
    base = np.array([0.0, 0.0, DEFAULT_PARAMS.stand_height_m])
    kin.update(base, np.array([0.0, 0.0, 0.0, 1.0]), DEFAULT_PARAMS.nominal_joint_angles_rad(NARROW_FOOT_HALF_WIDTH_M))
    below = float(kin.com()[2] - kin.thruster_positions()[:, 2].mean())
    return {"thruster_below_com_m": round(below, 4), "roll_torque_at_40n_nm": round(40.0 * below, 3),
            "foot_half_width_m": NARROW_FOOT_HALF_WIDTH_M,
            "max_ground_roll_torque_nm": round(kin.mass_kg * 9.81 * NARROW_FOOT_HALF_WIDTH_M, 3),
            "lateral_thrust_within_budget_n": round(kin.mass_kg * 9.81 * NARROW_FOOT_HALF_WIDTH_M / below, 2)}


def _markdown(d: dict) -> str:
    """The comparison with the paper's claims, as a Markdown report."""
    b, nb = d["beam_with_thrust"], d["beam_without_thrust"]
    p40, n40 = d["push_40n_with_thrust"], d["push_40n_without_thrust"]

    def fell(x: dict) -> str:
        return "survived" if x["survived"] else f"fell at {x['t_fail_s']:.2f} s"

    rows = [
        ("Beam walk 10 s with thrust survives", "yes", f"{fell(b)}, {b['distance_m']} m walked"),
        ("stable lateral position", "yes (plot)", f"RMS base y {b['rms_lateral_m'] * 1000:.2f} mm"),
        ("stable height", "yes (plot)", f"RMS height error {b['rms_height_err_m'] * 100:.2f} cm"),
        ("thrust <= 7 N", "yes", f"peak {max(b['peak_thrust_n']):.2f} N, p99 {b['thrust_p99_n']} N"),
        ("friction ratios within mu", "yes", f"MPC command max {b['max_mpc_friction_ratio']} <= mu = {MU}; "
                                            f"simulated contacts max {b['max_sim_friction_ratio']} (mu_sim 0.8)"),
        ("Beam walk without thrust", "not reported", fell(nb)),
        ("40 N push with thrust survives", "yes, re-stabilised by ~3 s", fell(p40)),
        ("40 N push without thrust falls", "yes, by ~2 s", fell(n40)),
    ]
    for tag, label in (("path_0.03m", "+-0.03 m (default)"), ("path_0.05m", "+-0.05 m")):
        w = d.get(f"largest_push_survived_with_thrust_n_{tag}")
        wo = d.get(f"largest_push_survived_without_thrust_n_{tag}")
        wo_txt = "falls even unpushed" if wo is None else f"{wo} N"
        rows.append((f"Largest push survived, touchdowns within {label}", "40 N with thrust",
                     f"{w} N with thrust; {wo_txt} without"))
        best = d.get(f"push_at_best_with_thrust_{tag}")
        if best:
            wt = best["with_thrust"]
            rows.append((f"Re-stabilised after {best['force_n']} N ({label})", "by ~3 s",
                         f"{'yes' if wt['restabilised'] else 'no'}: at the end roll {wt['final_roll_rad']} rad, "
                         f"lateral offset {wt['final_lateral_m']} m (criterion: last 0.5 s within 0.05 rad and 0.02 m)"))
            rows.append((f"Thruster pairs at {best['force_n']} N ({label})",
                         "right pair near 20 N 1.0-1.7 s, then left pair 1.7-2.8 s",
                         f"right pair active {wt['right_pair_active_s']} s (peak {wt['right_pair_peak_n']} N at "
                         f"{wt['right_pair_peak_t_s']} s); left pair active {wt['left_pair_active_s']} s "
                         f"(peak {wt['left_pair_peak_n']} N)"))
    lines = ["# Paper reproduction (section V)", "",
             "Generated by `python scripts/reproduce_paper.py` (quadprog, dense, horizon 5, MPC 100 Hz,",
             "sim 1 kHz); numbers below are copied from `paper_reproduction.json` by that script.", "",
             "| claim | paper | our model |", "|---|---|---|"]
    lines += [f"| {a} | {b_} | {c} |" for a, b_, c in rows]
    arm = d["roll_budget"]
    lines += ["", "## Why the 40 N push is not survived here", "",
              f"The thrusters sit at the knees, {arm['thruster_below_com_m']:.3f} m below the whole-body CoM "
              "at the narrow stance, so a lateral thrust that cancels a 40 N push also applies a roll "
              f"torque of about {arm['roll_torque_at_40n_nm']:.2f} N m. With the feet "
              f"{arm['foot_half_width_m']} m either side of the centre line, the ground can resist at most "
              f"m g x {arm['foot_half_width_m']} = {arm['max_ground_roll_torque_nm']:.2f} N m before a "
              "foot unloads, i.e. at most "
              f"{arm['lateral_thrust_within_budget_n']:.1f} N of lateral thrust. The paper does not give its "
              "thruster geometry; with ours, the push the robot survives is bounded by that roll budget, and the honest figures are the bisection results "
              "above (with versus without thrust). After the largest survived pushes the robot keeps walking "
              "but leaning toward the push, held by the right pair, instead of re-centring as in the "
              "paper (see the re-stabilised rows): the touchdown clamp leaves no room to step under the "
              "body, and a 5-step (50 ms) horizon cannot plan a recovery.", "",
              "Figures: `figures/beam/`, `figures/push_40n/`, `figures/push_best_*`.", ""]
    if "provenance" in d:
        lines += [d["provenance"]["sentence"], ""]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("reports"))
    ap.add_argument("--tol", type=float, default=0.5, help="bisection tolerance (N)")
    ap.add_argument("--allow-dirty", action="store_true",
                    help="write into the repository's reports/ even from a tree with uncommitted changes (the "
                         "report then says so)")
    args = ap.parse_args()
    from qpbench_husky.envinfo import git_commit
    from qpbench_husky.errors import InputError
    from qpbench_husky.report.provenance import Provenance, check_publishable

    commit = git_commit()
    provenance = Provenance((commit or "unknown",), commit, args.allow_dirty)
    try:  # refused before the runs, not after them
        check_publishable(provenance, args.out / "paper_reproduction.md")
    except InputError as exc:
        print(f"reproduce_paper: error: {exc}", file=sys.stderr)
        return 2
    fig_dir = args.out / "figures"
    out: dict = {}
    beam = {th: run_scenario(RunOptions("beam", thrust=th)) for th in (True, False)}
    out["beam_with_thrust"] = _beam_figures(beam[True])
    out["beam_without_thrust"] = _beam_figures(beam[False])
    plot_run(beam[True], fig_dir / "beam", force=True)  # the committed figures are this script's own
    push40 = {th: _push(40.0, th) for th in (True, False)}
    out["push_40n_with_thrust"] = {k: push40[True].summary[k] for k in ("survived", "t_fail_s", "peak_thrust_n")}
    out["push_40n_without_thrust"] = {k: push40[False].summary[k] for k in ("survived", "t_fail_s")}
    plot_push_comparison(push40[True], push40[False], fig_dir / "push_40n", force=True)
    for path, tag in ((None, "path_0.03m"), (0.05, "path_0.05m")):
        best = {}
        for th in (True, False):
            force, probes = _largest_survived_push(th, 40.0, args.tol, path)
            best[th] = force
            key = "with" if th else "without"
            out[f"largest_push_survived_{key}_thrust_n_{tag}"] = None if force is None else round(force, 2)
            out[f"bisection_probes_{key}_thrust_{tag}"] = probes
        if best[True]:
            at_best = {th: _push(best[True], th, path) for th in (True, False)}
            out[f"push_at_best_with_thrust_{tag}"] = {
                "force_n": round(best[True], 2), "with_thrust": _thruster_pairs(at_best[True], 1.0),
                "without_thrust_survived": at_best[False].summary["survived"],
                "without_thrust_t_fail_s": at_best[False].summary["t_fail_s"]}
            plot_push_comparison(at_best[True], at_best[False], fig_dir / f"push_best_{tag}", force=True)
    out["roll_budget"] = _roll_budget()
    out["provenance"] = {**provenance.as_dict(), "sentence": provenance.sentence()}
    args.out.mkdir(parents=True, exist_ok=True)
    tmp = args.out / "paper_reproduction.json.tmp"
    tmp.write_text(json.dumps(out, indent=2) + "\n")
    tmp.replace(args.out / "paper_reproduction.json")
    tmp = args.out / "paper_reproduction.md.tmp"
    tmp.write_text(_markdown(out))
    tmp.replace(args.out / "paper_reproduction.md")
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
