"""The README's Results figure: clutter-removal success and completion per planner and object
set, with 95 % Wilson intervals (a 20-round set holds ~110 attempts: a bar alone hides that two
planners 5 points apart can be level).

From the clutter summaries of ``evaluate.py`` runs (``NAME=DIR``, ``DIR/clutter/<protocol>/
<set>/summary.json``):

    python scripts/plot_clutter_results.py --out docs/figures/clutter_results.png \\
        "PointNetGPD-style=outputs/clutter/pointnetgpd/pointnetgpd_n500" ...

or from the pooled counts of ``scripts/pool_clutter.py`` (``--pooled JSON``, the planners
named as there; all of them without names):

    python scripts/plot_clutter_results.py --pooled docs/figures/clutter_seeds012.json \\
        "graspnet2 (defaults)" PointNetGPD-style GQ-CNN-style

A set a planner was not run on is left empty.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from graspnet2.vis.plots.canvas import new_figure, save_figure

# (numerator, denominator) of each rate in a summary
RATES = {"success": ("successes", "attempts"), "completion": ("removed", "objects")}


def wilson_interval(k: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of ``k`` successes in ``n`` trials (scipy's): unlike the
    normal one it stays inside [0, 1] near 100 %, where these rates live; NaN for no trials."""
    if n <= 0:
        return (float("nan"), float("nan"))
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=0.95, method="wilson")
    return (float(ci.low), float(ci.high))


def summaries_from_dirs(entries: list[str], protocol: str, sets: list[str]) -> dict[str, dict]:
    """``{planner: {set: summary}}`` from ``NAME=DIR`` entries (a missing set left out)."""
    out: dict[str, dict] = {}
    for entry in entries:
        name, folder = entry.split("=", 1)
        out[name] = {}
        for s in sets:
            path = Path(folder) / "clutter" / protocol / s / "summary.json"
            if path.is_file():
                out[name][s] = json.loads(path.read_text())
    return out


def summaries_from_pooled(path: Path, names: list[str]) -> dict[str, dict]:
    """``{planner: {set: counts}}`` of the named planners (all: no names) in a pool JSON."""
    planners = json.loads(path.read_text())["planners"]
    unknown = [n for n in names if n not in planners]
    if unknown:
        raise SystemExit(f"{path} has no planner {unknown}; it has {sorted(planners)}")
    return {n: planners[n] for n in (names or planners)}


def plot(summaries: dict[str, dict], sets: list[str], title: str, out: Path) -> Path:
    """Grouped bars (planner x set x rate) in %, each with its Wilson interval and value."""
    columns = [(s, rate) for s in sets for rate in RATES]
    names = list(summaries)
    fig = new_figure(figsize=(9, 3.8), layout="constrained")
    ax = fig.add_subplot()
    width = 0.8 / len(columns)
    x = np.arange(len(names))
    for j, (s, rate) in enumerate(columns):
        num, den = RATES[rate]
        counts = [summaries[n].get(s) for n in names]
        value = [100 * c[num] / c[den] if c else np.nan for c in counts]
        low_high = [wilson_interval(c[num], c[den]) if c else (np.nan, np.nan) for c in counts]
        err = np.abs(100 * np.asarray(low_high).T - np.asarray(value))
        bars = ax.bar(
            x + (j - (len(columns) - 1) / 2) * width,
            value,
            width,
            yerr=err,
            capsize=2,
            error_kw={"elinewidth": 0.8},
            label=f"{s} {rate}",
        )
        ax.bar_label(
            bars,
            labels=[f"{v:.0f}" if np.isfinite(v) else "" for v in value],
            fontsize=7,
            label_type="center",
        )
    ax.set_xticks(x, names, fontsize=8)
    ax.set_ylabel("% (bars: 95 % Wilson interval)")
    ax.set_ylim(0, 118)
    ax.set_title(title)
    ax.legend(fontsize=8, ncols=len(columns), loc="upper center")
    return save_figure(fig, out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("results", nargs="*", help="NAME=DIR, or planner names with --pooled")
    parser.add_argument("--pooled", type=Path, help="a scripts/pool_clutter.py JSON")
    parser.add_argument("--protocol", default="paper")
    parser.add_argument("--sets", nargs="+", default=["novel", "known"])
    parser.add_argument("--title")
    parser.add_argument("--out", type=Path, default=Path("docs/figures/clutter_results.png"))
    args = parser.parse_args()
    if args.pooled:
        summaries = summaries_from_pooled(args.pooled, args.results)
    elif args.results:
        summaries = summaries_from_dirs(args.results, args.protocol, args.sets)
    else:
        parser.error("give NAME=DIR entries or --pooled JSON")
    rounds = sorted({c["rounds"] for by_set in summaries.values() for c in by_set.values()})
    title = args.title or (
        f"Simulated clutter removal ({args.protocol} protocol, "
        f"{'/'.join(map(str, rounds))} rounds per set)"
    )
    print(plot(summaries, args.sets, title, args.out))


if __name__ == "__main__":
    main()
