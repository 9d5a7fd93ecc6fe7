"""Study which quality label ranks grasps usefully -> outputs/bench/quality_labels.{json,png}.

Analytic objects (a 40 mm cube, a 30 x 60 x 100 mm box; centre of mass at the origin), contacts
by exact line/box intersection. Grasps: the closing line is offset from the centre by 0-15 mm
(along each of the two face axes) and tilted by 0-15 degrees (in the plane of the offset and
across it). Labels compared on the same grasps:

* raw: soft-finger Q_fc (``ferrari_canny``), the paper's Q_fc with the Dex-Net torsion term;
* no_torsion: ``ferrari_canny_no_torsion`` (hard contacts, jaw-axis torsion dropped);
* pad: each finger pad as 4 hard contacts at the corners of a 10 x 10 mm square around the
  contact point (same normal), full-space ``ferrari_canny`` with soft_finger_radius=0;
* each normalised by its value for the ideal pinch through the centre (``reference_quality``;
  the pad label by the pad pinch) at label generation's width, min(smallest extent, 60 mm max
  opening), and, for comparison, at the 60 mm max opening.

For each label: spread over force-closure grasps and Spearman rank correlation with the offset
and with the tilt (a useful label falls as either grows).

Run: .venv/bin/python bench/quality_labels.py [--step 1]   (about 2 minutes, mostly the pads)
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import numpy as np
from scipy.stats import spearmanr

from graspnet2.quality import (
    GraspQualityConfig,
    ferrari_canny,
    ferrari_canny_no_torsion,
    reference_quality,
)
from graspnet2.quality.scores import pinch_contacts

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

log = logging.getLogger(__name__)
OUT_DIR = Path(__file__).resolve().parents[1] / "outputs" / "bench"
CONFIG = GraspQualityConfig()  # mu 0.2, 8 edges, soft radius 5 mm
MAX_OPENING_M = 0.060  # the default gripper's maximum opening
PAD_HALF_M = 0.005
OFFSETS_M = np.arange(0, 16) * 1e-3
TILTS_DEG = np.arange(0, 16, 1.0)


@dataclass(frozen=True)
class Case:
    """One object and closing axis."""

    name: str
    extents_m: tuple[float, float, float]
    closing_axis: int


CASES = (
    Case("cube40_x", (0.04, 0.04, 0.04), 0),
    Case("box30x60x100_x", (0.03, 0.06, 0.10), 0),
    Case("box30x60x100_y", (0.03, 0.06, 0.10), 1),
)


def line_box(half: np.ndarray, origin: np.ndarray, u: np.ndarray):
    """Entry/exit points and outward face normals of the line origin + t u through the box.

    Returns:
        (points (2, 3), normals (2, 3)) or None when the line misses the box.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - origin) / u, (half - origin) / u
    lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
    lo[u == 0], hi[u == 0] = -np.inf, np.inf
    i_in, i_out = int(np.argmax(lo)), int(np.argmin(hi))
    t_in, t_out = lo[i_in], hi[i_out]
    if not t_in < t_out:
        return None
    n_in, n_out = np.zeros(3), np.zeros(3)
    n_in[i_in] = -np.sign(u[i_in])
    n_out[i_out] = np.sign(u[i_out])
    return np.stack([origin + t_in * u, origin + t_out * u]), np.stack([n_in, n_out])


def pad_corners(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, 8, 3) pad-corner contacts and normals: a 10 x 10 mm square per contact.

    The square lies in the contact's (axis-aligned) face, its sides along the face's axes.
    """
    e = np.eye(3)
    k = np.abs(normals).argmax(-1)  # (K, 2) face axis of each contact
    t1, t2 = e[(k + 1) % 3], e[(k + 2) % 3]
    signs = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)
    corners = points[:, :, None] + PAD_HALF_M * (
        signs[None, None, :, :1] * t1[:, :, None] + signs[None, None, :, 1:] * t2[:, :, None]
    )
    K = points.shape[0]
    return corners.reshape(K, 8, 3), np.repeat(normals, 4, axis=1)


def sweep(case: Case, offsets_m: np.ndarray, tilts_deg: np.ndarray):
    """All grasps of a case: dict of (K,) arrays and (K, 2, 3) contacts."""
    half = 0.5 * np.asarray(case.extents_m)
    e = np.eye(3)
    axis = e[case.closing_axis]
    perp = [e[i] for i in range(3) if i != case.closing_axis]
    rows = {k: [] for k in ("offset_m", "tilt_deg", "offset_dir", "tilt_plane")}
    pts, nrm = [], []
    for od, off_axis in enumerate(perp):
        for tp, tilt_axis in enumerate((off_axis, perp[1 - od])):
            for off in offsets_m:
                for tilt in tilts_deg:
                    th = np.radians(tilt)
                    u = np.cos(th) * axis + np.sin(th) * tilt_axis
                    hit = line_box(half, off * off_axis, u)
                    if hit is None:
                        continue
                    pts.append(hit[0])
                    nrm.append(hit[1])
                    for k, v in zip(rows, (off, tilt, od, tp), strict=True):
                        rows[k].append(v)
    out = {k: np.asarray(v) for k, v in rows.items()}
    out["points"], out["normals"] = np.asarray(pts), np.asarray(nrm)
    return out


def spread(values: np.ndarray) -> dict:
    """Spread statistics of positive label values."""
    v = values[values > 0]
    if v.size == 0:
        return {"n": 0}
    p10, p50, p90 = np.percentile(v, [10, 50, 90])
    return {
        "n": int(v.size),
        "min": float(v.min()),
        "max": float(v.max()),
        "median": float(p50),
        "max_over_min": float(v.max() / v.min()),
        "p90_minus_p10_over_median": float((p90 - p10) / p50),
        "coefficient_of_variation": float(v.std() / v.mean()),
    }


def rank_corr(x: np.ndarray, y: np.ndarray) -> float | None:
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(spearmanr(x, y).statistic)


def reference_width(case: Case, rule: str) -> float:
    """The pinch width the labels are normalised by.

    "planner": what graspnet2.labelling uses, min(smallest object extent, max opening);
    "max_opening": the gripper's maximum opening for every object.
    """
    if rule == "planner":
        return float(min(min(case.extents_m), MAX_OPENING_M))
    return MAX_OPENING_M


def references(case: Case, center: np.ndarray, torque_scale: float, width: float) -> dict:
    """Each label's value for the ideal pinch through the centre at ``width``."""
    ref_raw = reference_quality(center, torque_scale, width, GraspQualityConfig(score_mode="raw"))
    ref_nt = reference_quality(center, torque_scale, width, CONFIG)
    rp, rn = pinch_contacts(center, width, np.eye(3)[case.closing_axis])
    rpp, rpn = pad_corners(rp, rn)
    kw = dict(mu=CONFIG.mu, num_cone_edges=CONFIG.num_cone_edges, torque_scale=torque_scale)
    ref_pad = float(ferrari_canny(rpp, rpn, center, **kw, soft_finger_radius=0.0)[0])
    return {"raw": ref_raw, "no_torsion": ref_nt, "pad": ref_pad, "width_m": width}


def _ratio(v: np.ndarray, num: np.ndarray, den: np.ndarray) -> float | None:
    a, b = v[num], v[den]
    if a.size == 0 or b.size == 0 or np.mean(b) == 0:
        return None
    return float(np.mean(a) / np.mean(b))


def label_stats(v: np.ndarray, g: dict) -> dict:
    """Spread, rank correlations and effect sizes of one label over one case's grasps."""
    off, tilt = g["offset_m"], g["tilt_deg"]
    pos = v > 0
    untilted, centred = tilt == 0, off == 0
    return {
        "spread_over_positive": spread(v),
        "fraction_clipped_at_1": float(np.mean(v[pos] >= 1.0)) if pos.any() else 0.0,
        "spearman_vs_offset_positive": rank_corr(off[pos], v[pos]),
        "spearman_vs_tilt_positive": rank_corr(tilt[pos], v[pos]),
        "spearman_vs_offset_untilted": rank_corr(off[pos & untilted], v[pos & untilted]),
        "spearman_vs_tilt_centred": rank_corr(tilt[pos & centred], v[pos & centred]),
        "ratio_offset15_over_offset0_untilted": _ratio(
            v, untilted & np.isclose(off, 0.015), untilted & centred
        ),
        "ratio_tilt10_over_tilt0_centred": _ratio(v, centred & (tilt == 10), centred & untilted),
    }


def analyse_case(case: Case, step: int) -> tuple[dict, dict]:
    g = sweep(case, OFFSETS_M[::step], TILTS_DEG[::step])
    center = np.zeros(3)
    torque_scale = 1.0 / float(np.linalg.norm(0.5 * np.asarray(case.extents_m)))
    kw = dict(mu=CONFIG.mu, num_cone_edges=CONFIG.num_cone_edges, torque_scale=torque_scale)
    start = time.perf_counter()
    raw = ferrari_canny(g["points"], g["normals"], center, **kw, soft_finger_radius=0.005)
    t_raw = time.perf_counter()
    nt = ferrari_canny_no_torsion(g["points"], g["normals"], center, **kw)
    t_nt = time.perf_counter()
    pp, pn = pad_corners(g["points"], g["normals"])
    pad = ferrari_canny(pp, pn, center, **kw, soft_finger_radius=0.0)
    t_pad = time.perf_counter()
    q_b = raw > 0
    values = {"raw": raw, "no_torsion": q_b * nt, "pad": pad}
    k = len(raw)
    stats = {
        "grasps": k,
        "torque_scale_per_m": torque_scale,
        "force_closure_fraction_soft": float(q_b.mean()),
        "pad_positive_fraction": float((pad > 0).mean()),
        "max_tilt_in_soft_closure_deg": float(g["tilt_deg"][q_b].max()) if q_b.any() else None,
        "ms_per_grasp": {
            "raw": 1e3 * (t_raw - start) / k,
            "no_torsion": 1e3 * (t_nt - t_raw) / k,
            "pad": 1e3 * (t_pad - t_nt) / k,
        },
        "labels": {name: label_stats(v, g) for name, v in values.items()},
        "normalised": {},
    }
    labels = dict(values)
    for rule in ("planner", "max_opening"):
        ref = references(case, center, torque_scale, reference_width(case, rule))
        normalised = {name: np.clip(v / ref[name], 0, 1) for name, v in values.items()}
        stats["normalised"][rule] = {
            "reference": ref,
            "labels": {name: label_stats(v, g) for name, v in normalised.items()},
        }
        labels.update({f"{name}/{rule}": v for name, v in normalised.items()})
    return stats, {"g": g, "labels": labels}


PLOTTED = (
    ("raw/planner", "-"),
    ("pad/planner", "-"),
    ("no_torsion/planner", "-"),
    ("no_torsion/max_opening", "--"),
)


def plot(results: dict, path: Path) -> None:
    """Label vs offset, label vs tilt, and histograms, one column per case."""
    names = list(results)
    fig, axes = plt.subplots(3, len(names), figsize=(5 * len(names), 12))
    for col, name in enumerate(names):
        g, lab = results[name]["g"], results[name]["labels"]
        off_mm, tilt = 1e3 * g["offset_m"], g["tilt_deg"]
        first = (g["offset_dir"] == 0) & (g["tilt_plane"] == 0)
        for row, sel, x, xlabel, title in (
            (0, first & (tilt == 0), off_mm, "offset from centre (mm)", "untilted, vs offset"),
            (1, first & (off_mm == 0), tilt, "tilt (deg)", "centred, vs tilt (dotted: arctan mu)"),
        ):
            ax = axes[row, col]
            for key, style in PLOTTED:
                ax.plot(x[sel], lab[key][sel], style, marker="o", ms=3, label=key)
            ax.set(title=f"{name}: {title}", xlabel=xlabel, ylabel="normalised label")
            ax.set_ylim(0, 1.05)
            ax.legend(fontsize=7)
        axes[1, col].axvline(np.degrees(np.arctan(CONFIG.mu)), color="k", ls=":", lw=1)
        ax = axes[2, col]
        bins = np.linspace(0, 1, 41)
        for key, _ in PLOTTED:
            v = lab[key][lab[key] > 0]
            ax.hist(v, bins=bins, alpha=0.45, label=f"{key} (n={v.size})")
        ax.set(title=f"{name}: over positive grasps", xlabel="normalised label", ylabel="grasps")
        ax.legend(fontsize=7)
    fig.suptitle(
        "normalised labels; '/planner': pinch width min(extent, 60 mm), '/max_opening': 60 mm"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def summarise(stats: dict) -> dict:
    """Ranges over the cases of the figures the recommendation rests on."""

    def rng(values):
        values = [v for v in values if v is not None]
        return [min(values), max(values)] if values else None

    out = {}
    for name in ("raw", "no_torsion", "pad"):
        per_case = [c["labels"][name] for c in stats.values()]
        out[name] = {
            "coefficient_of_variation": rng(
                [c["spread_over_positive"]["coefficient_of_variation"] for c in per_case]
            ),
            "max_over_min": rng([c["spread_over_positive"]["max_over_min"] for c in per_case]),
            "spearman_vs_offset_positive": rng(
                [c["spearman_vs_offset_positive"] for c in per_case]
            ),
            "spearman_vs_tilt_positive": rng([c["spearman_vs_tilt_positive"] for c in per_case]),
            "spearman_vs_offset_untilted": rng(
                [c["spearman_vs_offset_untilted"] for c in per_case]
            ),
            "ratio_offset15_over_offset0_untilted": rng(
                [c["ratio_offset15_over_offset0_untilted"] for c in per_case]
            ),
            "ratio_tilt10_over_tilt0_centred": rng(
                [c["ratio_tilt10_over_tilt0_centred"] for c in per_case]
            ),
        }
        for rule in ("planner", "max_opening"):
            norm = [c["normalised"][rule]["labels"][name] for c in stats.values()]
            out[name][f"normalised_{rule}"] = {
                "median": rng([c["spread_over_positive"]["median"] for c in norm]),
                "fraction_clipped_at_1": rng([c["fraction_clipped_at_1"] for c in norm]),
            }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=int, default=1, help="use every n-th offset and tilt")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    stats, raw = {}, {}
    for case in CASES:
        stats[case.name], raw[case.name] = analyse_case(case, args.step)
        log.info(
            "%s: %d grasps, ms per grasp %s",
            case.name,
            stats[case.name]["grasps"],
            stats[case.name]["ms_per_grasp"],
        )
    result = {
        "setup": {
            "mu": CONFIG.mu,
            "num_cone_edges": CONFIG.num_cone_edges,
            "soft_finger_radius_m": CONFIG.soft_finger_radius,
            "pad_square_m": 2 * PAD_HALF_M,
            "offsets_mm": (1e3 * OFFSETS_M[:: args.step]).tolist(),
            "tilts_deg": TILTS_DEG[:: args.step].tolist(),
            "torque_scale": "1 / largest centre-to-vertex distance",
            "reference_width": "planner: min(smallest extent, max opening); also max opening",
            "max_opening_m": MAX_OPENING_M,
        },
        "cases": stats,
    }
    result["summary"] = summarise(stats)
    (OUT_DIR / "quality_labels.json").write_text(json.dumps(result, indent=2) + "\n")
    plot(raw, OUT_DIR / "quality_labels.png")
    log.info("%s", json.dumps(result, indent=2))
    log.info("wrote %s", OUT_DIR / "quality_labels.json")


if __name__ == "__main__":
    main()
