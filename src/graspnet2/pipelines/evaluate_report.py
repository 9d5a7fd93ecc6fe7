"""The markdown report of an evaluation run: RAHP and clutter tables, with the oracles' rows
for reference.
"""

from __future__ import annotations

import math
from typing import Any


def finite_or_none(value: Any) -> float | None:
    """``value`` as a float when it is a finite number, else None (JSON has no NaN)."""
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else None


def _pct(value: Any) -> str:
    v = finite_or_none(value)
    return "n/a" if v is None else f"{100 * v:.1f} %"


def markdown_report(
    name: str,
    rahp: dict[str, Any] | None,
    clutter: dict[str, Any] | None,
    references: dict[str, dict[str, Any]] | None = None,
) -> str:
    """``report.md``: a RAHP table and a Table-I-like clutter table.

    ``references`` (:func:`graspnet2.pipelines.evaluate.oracle_references`) adds the label
    oracle's rows as the ceiling; an empty dict adds a line saying how to get them; None (the
    oracle's own report) neither.
    """
    lines = [f"# Evaluation of {name}", ""]
    if rahp:
        lines += _rahp_section(rahp)
    if clutter:
        lines += _clutter_section(clutter, references)
    return "\n".join(lines)


def _rahp_section(rahp: dict[str, Any]) -> list[str]:
    """The report's RAHP table (one row per test set) and how to read it."""
    lines = [
        "## Recall at high precision (paper VI.A)",
        "",
        f"Judge: {next(iter(rahp.values())).get('judge', 'analytic')}.",
        "",
        "| test set | views | scenes | RAHP | threshold | R@95 % | R@90 % | R@50 % | AP | "
        "per-view RAHP (oracle t) | view-mean RAHP (one t) | top-5 precision | s / view |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [_rahp_row(set_name, res) for set_name, res in rahp.items()]
    lines += [
        "",
        "Per-view RAHP: each view's own threshold (an oracle no robot has), recall averaged "
        "over the views with labels; view-mean RAHP: the pooled threshold, recall averaged "
        "over views (docs/evaluation.md); top-5 precision: the share of each view's first 5 "
        "grasps, in the planner's order, that the judge passes, averaged over views.",
    ]
    lines.append("")
    return lines


def _rahp_row(set_name: str, res: dict[str, Any]) -> str:
    """One test set's row of the RAHP table."""
    m = res["metrics"]
    thr = "never reached" if res["threshold"] is None else f"{res['threshold']:.3f}"
    at = round(100 * float(res.get("target_precision") or 0.99))
    return (
        f"| {set_name} | {int(m['num_views'] or 0)} | {int(m['num_scenes'] or 0)} | "
        f"{_pct(m['rahp'])} | {thr} | {_pct(m.get('recall_at_p95'))} | "
        f"{_pct(m.get('recall_at_p90'))} | "
        f"{_pct(m.get('recall_at_p50'))} | {_pct(m['average_precision'])} | "
        f"{_pct(m.get(f'view_recall_at_p{at}'))} | "
        f"{_pct(m.get(f'mean_recall_at_p{at}'))} | {_pct(m.get('top5_precision'))} | "
        f"{(m['seconds_per_view'] or float('nan')):.3f} |"
    )


def _clutter_section(
    clutter: dict[str, Any], references: dict[str, dict[str, Any]] | None
) -> list[str]:
    """The report's clutter table: this planner's sets, then the label oracle's rows."""
    p = clutter["protocol"]
    lines = [
        f"## Clutter removal, protocol {p['name']} (paper VI.B, Table I)",
        "",
        "| objects | rounds | attempts | SR | CR | SR std over seeds | CR std | planner s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += [_clutter_row(set_name, s) for set_name, s in clutter["sets"].items()]
    for ref_name, ref in (references or {}).items():
        for set_name, s in ref["sets"].items():
            if set_name in clutter["sets"]:
                label = f"{set_name}: {ref_name} (label oracle, privileged ceiling)"
                lines.append(_clutter_row(label, s))
    lines += _outcome_lines(clutter["sets"])
    if references is not None and not references and clutter["sets"]:
        lines += [
            "",
            "The ceiling of learning from the labels: `python evaluate.py "
            "grasp_planner=label_oracle tasks=[clutter]` with the same run_name adds the "
            "label oracle's rows here.",
        ]
    lines.append("")
    return lines


#: How report.md words ClutterSummary.stopped_short_by's keys.
_STOPPED_BY = {
    "object": "on an object",
    "ground": "on the ground",
    "ground and object": "on the ground and an object",
    "unrecorded": "not recorded",
}


def _outcome_lines(sets: dict[str, dict[str, Any]]) -> list[str]:
    """Below the table, where each set's attempts went (summaries from before these counts
    have none to show).
    """
    lines = []
    for set_name, s in sets.items():
        reasons = s.get("attempt_reasons")
        if reasons:
            told = ", ".join(f"{n} {reason}" for reason, n in sorted(reasons.items()))
            by = s.get("stopped_short_by") or {}
            on = ", ".join(f"{n} {_STOPPED_BY.get(w, w)}" for w, n in sorted(by.items()))
            on = f" ({on})" if on else ""
            lines.append(
                f"- {set_name}: attempts {told}; {s.get('stopped_short', 0)} stopped short of "
                f"their planned depth{on}; {s.get('fell_out', 0)} objects fell out of the tote"
            )
    return ["", *lines] if lines else []


def _clutter_row(label: str, s: dict[str, Any]) -> str:
    """One row of the clutter table: an object set's rates, first column ``label``."""
    return (
        f"| {label} | {s['rounds']} | {s['attempts']} | {_pct(s['success_rate'])} | "
        f"{_pct(s['completion_rate'])} | {_pct(s['success_rate_std'])} | "
        f"{_pct(s['completion_rate_std'])} | "
        f"{(s['planner_seconds_mean'] or float('nan')):.3f} |"
    )
