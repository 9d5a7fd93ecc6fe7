"""Pooling agreement records (:func:`graspnet2.eval.agreement.study_view`) into confusion
matrices, kappa, each planner's precision under both judges and the tables of
docs/evaluation.md.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np


def confusion(records: list[dict[str, Any]], variant: str = "labels") -> dict[str, int]:
    """Counts of (check positive?, simulated success?) under one check variant."""
    out = {"check+sim+": 0, "check+sim-": 0, "check-sim+": 0, "check-sim-": 0}
    for r in records:
        c = "check+" if r["check"][variant] == "positive" else "check-"
        s = "sim+" if r["sim"]["success"] else "sim-"
        out[c + s] += 1
    return out


def agreement_metrics(counts: dict[str, int]) -> dict[str, float | None]:
    """Accuracy, and the check's precision / recall / Cohen's kappa against execution."""
    tp, fp = counts["check+sim+"], counts["check+sim-"]
    fn, tn = counts["check-sim+"], counts["check-sim-"]
    n = tp + fp + fn + tn
    if n == 0:
        return {"n": 0, "accuracy": None, "precision": None, "recall": None, "kappa": None}
    acc = (tp + tn) / n
    pe = ((tp + fp) * (tp + fn) + (fn + tn) * (fp + tn)) / n**2
    return {
        "n": n,
        "accuracy": acc,
        "precision": tp / (tp + fp) if tp + fp else None,
        "recall": tp / (tp + fn) if tp + fn else None,
        "kappa": (acc - pe) / (1 - pe) if pe < 1 else None,
    }


def agreement_figure(variant: str, studies: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """One check variant's agreement with execution, pooled over studies (name -> records),
    and per study and per grasp source (planner or label source):
    docs/figures/agreement_summary.json.
    """
    pooled = [r for rs in studies.values() for r in rs]
    missing = sum(variant not in r["check"] for r in pooled)
    if missing:
        raise ValueError(f"{missing} records lack the check {variant!r}: recheck them first")

    def block(records: list[dict[str, Any]]) -> dict[str, Any]:
        counts = confusion(records, variant)
        m = agreement_metrics(counts)
        return {
            "kappa": m["kappa"],
            "precision": m["precision"],
            "recall": m["recall"],
            "grasps": m["n"],
            "confusion": counts,
        }

    planners = sorted({r["planner"] for r in pooled})
    return {
        "check": variant,
        **block(pooled),
        "studies": {name: block(rs) for name, rs in studies.items()},
        "sources": {p: block([r for r in pooled if r["planner"] == p]) for p in planners},
    }


def _mass_bin(mass: float | None) -> str:
    if mass is None:
        return "none"
    for hi, label in ((0.005, "<5 g"), (0.02, "5-20 g"), (0.05, "20-50 g")):
        if mass < hi:
            return label
    return ">=50 g"


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Confusion matrices per variant, per-planner precision, what the disagreements are."""
    # the variants every record has (pooled studies may have been rechecked with others)
    variants = sorted(set.intersection(*(set(r["check"]) for r in records))) if records else []
    out: dict[str, Any] = {"num_grasps": len(records), "variants": {}}
    for v in variants:
        counts = confusion(records, v)
        out["variants"][v] = {"confusion": counts, **agreement_metrics(counts)}
    planners: dict[str, Any] = {}
    for name in sorted({r["planner"] for r in records}):
        rs = [r for r in records if r["planner"] == name]
        planners[name] = {
            "grasps": len(rs),
            "views": len({(r["scene_id"], r["view_index"]) for r in rs}),
            "sim_success": float(np.mean([r["sim"]["success"] for r in rs])),
            **{
                f"check_positive/{v}": float(np.mean([r["check"][v] == "positive" for r in rs]))
                for v in variants
            },
        }
    out["planners"] = planners
    # what the disagreements are made of, per check variant
    out["disagreements"] = {}
    for v in variants:
        fn = [r for r in records if r["check"].get(v) != "positive" and r["sim"]["success"]]
        fp = [r for r in records if r["check"].get(v) == "positive" and not r["sim"]["success"]]
        out["disagreements"][v] = {
            "check_negative_sim_success_by_outcome": _count(r["check"][v] for r in fn),
            "check_positive_sim_failure_by_reason": _count(r["sim"]["reason"] for r in fp),
            "check_positive_sim_failure_by_mass": _count(
                _mass_bin(r["object_mass_kg"]) for r in fp
            ),
            "check_positive_sim_failure_by_planner": _count(r["planner"] for r in fp),
        }
    out["sim_success_by_mass"] = {
        b: {"grasps": len(g), "success": float(np.mean([r["sim"]["success"] for r in g]))}
        for b, g in _group(records, lambda r: _mass_bin(r["object_mass_kg"])).items()
    }
    out["sim_failure_reasons"] = _count(
        r["sim"]["reason"] for r in records if not r["sim"]["success"]
    )
    out["check_outcomes"] = _count(r["check"].get("labels", "?") for r in records)
    out["moved_in_settling"] = int(sum(bool(r["object_moved"]) for r in records))
    return out


def _count(values: Iterable[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        out[v] = out.get(v, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _group(records: list[dict[str, Any]], key: Callable[[dict[str, Any]], str]) -> dict:
    out: dict[str, list] = {}
    for r in records:
        out.setdefault(key(r), []).append(r)
    return dict(sorted(out.items()))


def summary_markdown(summary: dict[str, Any]) -> str:
    """The tables of docs/evaluation.md from :func:`summarise`'s output."""

    def pct(v: float | None) -> str:
        return "n/a" if v is None else f"{100 * v:.1f} %"

    lines = [
        f"{summary['num_grasps']} grasps.",
        "",
        "| check | check+ sim+ | check+ sim- | check- sim+ | check- sim- | accuracy | "
        "precision vs sim | recall vs sim | kappa |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for v, m in summary["variants"].items():
        c = m["confusion"]
        kappa = "n/a" if m["kappa"] is None else f"{m['kappa']:.2f}"
        lines.append(
            f"| {v} | {c['check+sim+']} | {c['check+sim-']} | {c['check-sim+']} | "
            f"{c['check-sim-']} | {pct(m['accuracy'])} | {pct(m['precision'])} | "
            f"{pct(m['recall'])} | {kappa} |"
        )
    variants = list(summary["variants"])
    lines += [
        "",
        "| planner | views | grasps | lifted in sim | "
        + " | ".join(f"positive: {v}" for v in variants)
        + " |",
        "|---|---|---|---|" + "---|" * len(variants),
    ]
    for name, p in summary["planners"].items():
        lines.append(
            f"| {name} | {p['views']} | {p['grasps']} | {pct(p['sim_success'])} | "
            + " | ".join(pct(p[f"check_positive/{v}"]) for v in variants)
            + " |"
        )
    return "\n".join(lines)
