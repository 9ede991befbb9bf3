"""The replay's cell plan: which cells to run, in which order, cut into which chunks (layer: bench).

A cell is (dataset, instance, solver, profile, mode, path); its result is one row of
:data:`~qpbench_husky.bench.results.RESULTS_SCHEMA`. Work is cut into chunks: all instances of one run
in step order when a mode or path needs state from the previous step (``warm`` mode: initvals = the
previous solution shifted; ``native`` path: a solver object set up once per run), otherwise pieces of
``chunk_size`` instances. Within an instance the cells run in a random order drawn from
``np.random.default_rng((seed, crc32(dataset | instance_id)))``, so solvers are interleaved rather than
run one after another, and a resumed campaign draws the same order. :mod:`.cells` runs a chunk.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..vocabulary import TARGET_PATH_PREFIX
from .profiles import not_applicable_reason
from .sources import ReplayInstance
from .timing import ADAPTIVE_CI_REL, RepeatPolicy

__all__ = ["CampaignConfig", "CellSpec", "InstanceTask", "Chunk", "all_cells", "plan_chunks", "cell_order"]


@dataclass(frozen=True)
class CampaignConfig:
    """What to run and how. ``timeout_s`` bounds one solver call; ``timing`` False = one call per
    cell (accuracy-only); ``reference`` False skips the reference solve (no cost error, no |du_0|)."""

    solvers: tuple[str, ...]
    profiles: tuple[str, ...] = ("default",)
    modes: tuple[str, ...] = ("cold",)
    paths: tuple[str, ...] = ("qpsolvers",)
    timing: bool = True
    policy: RepeatPolicy = field(default_factory=lambda: RepeatPolicy(ci_rel=ADAPTIVE_CI_REL))
    timeout_s: float = 1.0
    seed: int = 0
    reference: bool = True
    chunk_size: int = 50
    #: Solvers that have a native backend (None = all): native cells exist for these only.
    native_solvers: tuple[str, ...] | None = None
    #: (path, solvers) for registered extra paths (bench/paths.py): their cells exist for these only.
    path_solvers: tuple[tuple[str, tuple[str, ...]], ...] = ()

    @property
    def reference_timeout_s(self) -> float:
        """Deadline for one reference solve (several high-accuracy solver calls), seconds."""
        return max(10.0 * self.timeout_s, 5.0)

    @property
    def stateful(self) -> bool:
        """True when chunks must be whole runs in step order (a target path too: one emulator session
        per run, so a QP's count never depends on how runs were split among workers)."""
        return "warm" in self.modes or "native" in self.paths or any(p.startswith(TARGET_PATH_PREFIX)
                                                                      for p in self.paths)


@dataclass(frozen=True)
class CellSpec:
    """The part of a cell key below the instance."""

    solver: str
    profile: str
    mode: str
    path: str


@dataclass
class InstanceTask:
    """One instance with the cells still to run on it. ``prev_*`` name the previous instance of the
    same run (for warm starts); ``seeds`` hold previous-step solutions recorded by an earlier session,
    keyed by (solver, profile, path)."""

    dataset: str
    instance: ReplayInstance
    cells: tuple[tuple[int, CellSpec], ...]  # (position in the instance's random order, cell)
    prev_instance_id: str | None = None
    prev_meta: dict[str, Any] | None = None
    seeds: dict[tuple[str, str, str], np.ndarray] = field(default_factory=dict)


@dataclass
class Chunk:
    """Tasks a single worker process runs in order."""

    tasks: list[InstanceTask]

    @property
    def n_cells(self) -> int:
        """Number of cells in the chunk."""
        return sum(len(t.cells) for t in self.tasks)


def cell_order(dataset: str, instance_id: str, seed: int, n: int) -> np.ndarray:
    """The random permutation of ``n`` cells used for one instance (reproducible across resumes)."""
    stream = zlib.crc32(f"{dataset}|{instance_id}".encode())
    return np.random.default_rng((seed, stream)).permutation(n)


def all_cells(config: CampaignConfig) -> list[CellSpec]:
    """Every cell kind of one instance, in a fixed order (the random order is drawn over it). A profile
    that does not apply to a solver (``profiles.NOT_APPLICABLE``) has no cells; a path limited to some
    solvers (``config.path_solvers``) has cells for those only. Target paths replay cold only (their
    firmware starts every QP from scratch)."""
    limited = dict(config.path_solvers)
    return [CellSpec(s, p, m, a) for s in config.solvers for p in config.profiles for m in config.modes
            for a in config.paths
            if (a != "native" or config.native_solvers is None or s in config.native_solvers)
            and (a not in limited or s in limited[a])
            and not (m == "warm" and a.startswith(TARGET_PATH_PREFIX))
            and not_applicable_reason(s, p) is None]


def _run_sort_key(inst: ReplayInstance) -> tuple[int, int]:
    step = inst.meta.get("step_index")
    return (0, int(step)) if step is not None else (1, 0)


def plan_chunks(datasets: Sequence[tuple[str, Sequence[ReplayInstance]]], config: CampaignConfig,
                finished: set[tuple[str, ...]], stored_x: Mapping[tuple[str, ...], np.ndarray]) -> list[Chunk]:
    """Cut the unfinished cells of ``datasets`` into chunks.

    ``finished`` holds the keys already recorded; ``stored_x`` maps a recorded warm cell's key to
    its solution (used to warm-start the next step of a resumed sequence).
    """
    cells = all_cells(config)
    chunks: list[Chunk] = []
    for label, instances in datasets:
        runs: dict[str, list[ReplayInstance]] = {}
        for inst in instances:
            runs.setdefault(str(inst.meta.get("run_id") or ""), []).append(inst)
        for run in runs.values():
            run.sort(key=_run_sort_key)
            tasks: list[InstanceTask] = []
            prev: ReplayInstance | None = None
            for inst in run:
                order = cell_order(label, inst.instance_id, config.seed, len(cells))
                todo = tuple((pos, cells[i]) for pos, i in enumerate(order)
                             if (label, inst.instance_id, cells[i].solver, cells[i].profile, cells[i].mode,
                                 cells[i].path) not in finished)
                if todo:
                    seeds = {}
                    if prev is not None:
                        for _, c in todo:
                            key = (label, prev.instance_id, c.solver, c.profile, c.mode, c.path)
                            if c.mode == "warm" and key in stored_x:
                                seeds[(c.solver, c.profile, c.path)] = stored_x[key]
                    tasks.append(InstanceTask(label, inst, todo, prev.instance_id if prev else None,
                                              prev.meta if prev else None, seeds))
                prev = inst
            if not tasks:
                continue
            if config.stateful:
                chunks.append(Chunk(tasks))
            else:
                chunks.extend(Chunk(tasks[i:i + config.chunk_size])
                              for i in range(0, len(tasks), config.chunk_size))
    return chunks
