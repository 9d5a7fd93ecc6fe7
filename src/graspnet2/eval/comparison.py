"""Comparison across evaluation runs: their summaries and a table like paper Table I.

Each ``evaluate.py`` run leaves ``report.json`` in its output directory; these functions read
them back, so a Hydra sweep over planners and sample counts (``-m grasp_planner=A,B
grasp_planner.num_samples=500,1000``, conf/grasp_planner/) becomes one table and one figure
(:func:`graspnet2.vis.plots.plot_sampling_curves`, Fig. 6).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunSummary:
    """The numbers of one evaluation run that the comparison needs.

    Attributes:
        path: its ``report.json``.
        kind: the planner kind: the class of its ``_target_`` (``GQCNNPlanner``; reports
            from before ``_target_`` recorded ``kind``: ``network``, ``gqcnn``, ...).
        name: the planner's name.
        num_samples: candidates sampled per call (None for the network).
        rahp: pooled RAHP (None when the run had no RAHP).
        average_precision: pooled AP.
        seconds_per_view: median planner seconds per view.
        clutter: set name -> {"success_rate", "completion_rate", "rounds", ...}.
    """

    path: Path
    kind: str
    name: str
    num_samples: int | None
    rahp: float | None
    average_precision: float | None
    seconds_per_view: float | None
    clutter: dict[str, dict[str, Any]]


def load_run(path: str | Path) -> RunSummary:
    """A :class:`RunSummary` from a run directory or its ``report.json``."""
    path = Path(path)
    if path.is_dir():
        path = path / "report.json"
    report = json.loads(path.read_text())
    planner = report.get("planner") or {}
    rahp = report.get("rahp") or {}
    pooled = next(iter(rahp.values()))["metrics"] if rahp else {}
    clutter = (report.get("clutter") or {}).get("sets", {})
    samples = planner.get("num_samples")
    return RunSummary(
        path=path,
        kind=_planner_kind(planner),
        name=str(planner.get("name", "?")),
        num_samples=None if samples is None else int(samples),
        rahp=pooled.get("rahp"),
        average_precision=pooled.get("average_precision"),
        seconds_per_view=pooled.get("seconds_per_view"),
        clutter=clutter,
    )


def _planner_kind(planner: dict[str, Any]) -> str:
    if "kind" in planner:
        return str(planner["kind"])
    parts = str(planner.get("_target_", "?")).split(".")
    return parts[-2] if len(parts) > 1 and parts[-1].startswith("from_") else parts[-1]


def find_runs(*roots: str | Path) -> list[RunSummary]:
    """Every ``report.json`` under ``roots`` (recursively)."""
    runs = []
    for root in roots:
        for path in sorted(Path(root).rglob("report.json")):
            try:
                runs.append(load_run(path))
            except (OSError, ValueError, KeyError, StopIteration) as exc:
                log.warning("skipping %s: %s", path, exc)
    return runs


def _pct(value: Any) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{100 * value:.1f} %"


def comparison_table(runs: list[RunSummary]) -> str:
    """A markdown table like paper Table I (SR / CR, known and novel) plus RAHP and time."""
    lines = [
        "| planner | RAHP | AP | ms / view | known SR | known CR | novel SR | novel CR | rounds |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        known, novel = r.clutter.get("known", {}), r.clutter.get("novel", {})
        ms = "n/a" if r.seconds_per_view is None else f"{1e3 * r.seconds_per_view:.0f}"
        rounds = "/".join(str(s.get("rounds", "-")) for s in (known, novel) if s) or "-"
        lines.append(
            f"| {r.name} | {_pct(r.rahp)} | {_pct(r.average_precision)} | {ms} | "
            f"{_pct(known.get('success_rate'))} | {_pct(known.get('completion_rate'))} | "
            f"{_pct(novel.get('success_rate'))} | {_pct(novel.get('completion_rate'))} | {rounds} |"
        )
    return "\n".join(lines)
