"""Plots of a closed-loop run, like the paper's figures (CoM position, attitude with thrusts,
friction ratio per leg against the mu limit, and the with/without-thrust push comparison).

All functions write PNG files and return their paths; matplotlib runs on the Agg backend.

Layer: report.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..controller.mpc_qp import pyramid_friction_ratio  # noqa: E402
from ..robot.params import LEG_NAMES  # noqa: E402

if TYPE_CHECKING:
    from ..runner import RunResult

__all__ = ["plot_run", "plot_push_comparison"]


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)  # atomic: a reader never sees a half-written image
    return path


def _title(summary: dict) -> str:
    thrust = "with thrust" if summary.get("thrust_enabled", True) else "no thrust"
    end = "survived" if summary.get("survived") else f"fell at {summary.get('t_fail_s')} s"
    return f"{summary['scenario']} ({thrust}, {summary['solver']}, {summary['formulation']}): {end}"


def plot_run(result: RunResult, plot_dir: Path, mu: float = 0.6) -> list[Path]:
    """Write com_position.png, attitude_thrust.png and friction_ratio.png to ``plot_dir``."""
    plot_dir = Path(plot_dir)
    plot_dir.mkdir(parents=True, exist_ok=True)
    tr, summary = result.trace, result.summary
    t = tr["t_s"]
    out = []

    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for ax, k, name in zip(axes, range(3), ("x (forward)", "y (lateral)", "z (height)")):
        ax.plot(t, tr["base_pos_m"][:, k], lw=1.2)
        ax.set_ylabel(f"{name} [m]")
        ax.grid(alpha=0.3)
    axes[0].set_title(_title(summary))
    axes[-1].set_xlabel("time [s]")
    out.append(_save(fig, plot_dir / "com_position.png"))

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for k, name in enumerate(("roll", "pitch", "yaw")):
        ax1.plot(t, tr["rpy_rad"][:, k], lw=1.2, label=name)
    ax1.set_ylabel("attitude [rad]")
    ax1.legend(loc="upper right", ncol=3)
    ax1.grid(alpha=0.3)
    ax1.set_title(_title(summary))
    for k, leg in enumerate(LEG_NAMES):
        ax2.plot(t, tr["thrust_n"][:, k], lw=1.0, label=leg)
    ax2.set_ylabel("thrust [N]")
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="upper right", ncol=4)
    ax2.grid(alpha=0.3)
    out.append(_save(fig, plot_dir / "attitude_thrust.png"))

    if "controller/u0" in tr and len(tr["controller/u0"]):
        ratio = pyramid_friction_ratio(tr["controller/u0"], tr["controller/contact"].astype(bool))
        tm = tr["controller/t_s"]
        fig, axes = plt.subplots(4, 1, figsize=(8, 7), sharex=True)
        for k, (ax, leg) in enumerate(zip(axes, LEG_NAMES)):
            ax.plot(tm, ratio[:, k], ".", ms=2, label="MPC command")
            ax.axhline(mu, ls=":", color="k", label=f"mu = {mu}")
            ax.set_ylabel(f"{leg}")
            ax.set_ylim(0, max(1.0, mu * 1.3))
            ax.grid(alpha=0.3)
        axes[0].set_title("friction ratio max(|f_x|, |f_y|) / f_z per leg")
        axes[0].legend(loc="upper right", ncol=2)
        axes[-1].set_xlabel("time [s]")
        out.append(_save(fig, plot_dir / "friction_ratio.png"))
    return out


def plot_push_comparison(with_thrust: RunResult, without_thrust: RunResult, plot_dir: Path) -> Path:
    """push_comparison.png: lateral CoM position, roll and thrusts with and without thrust."""
    plot_dir = Path(plot_dir)
    plot_dir.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for result, style in ((with_thrust, "-"), (without_thrust, "--")):
        tr, s = result.trace, result.summary
        label = "with thrust" if s["thrust_enabled"] else "without thrust"
        if not s["survived"]:
            label += f" (fell at {s['t_fail_s']:.2f} s)"
        axes[0].plot(tr["t_s"], tr["base_pos_m"][:, 1], style, label=label)
        axes[1].plot(tr["t_s"], tr["rpy_rad"][:, 0], style, label=label)
    tr = with_thrust.trace
    for k, leg in enumerate(LEG_NAMES):
        axes[2].plot(tr["t_s"], tr["thrust_n"][:, k], lw=1.0, label=leg)
    axes[0].set_ylabel("CoM y [m]")
    axes[1].set_ylabel("roll [rad]")
    axes[2].set_ylabel("thrust [N]")
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"lateral push: with vs without thrust ({with_thrust.summary['scenario']})")
    return _save(fig, plot_dir / "push_comparison.png")
