"""The error budget for people: the summary (``magtwin budget --json`` keys), the per-source table, the PNG,
and the comparison with the seed paper's octant (docs/budget.md section 4)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from calibration.bench.sources import SOURCES

PAPER_MEAN_DEG = 2.9  # seed paper, Fig. 2B text: mean angular error over the octant
PAPER_MODE_DEG = 2.3  # its mode
AGREEMENT_DEG = 0.5
HEADLINE = ("mean_deg", "mode_deg", "p95_deg", "bench_mean_deg_p05", "bench_mean_deg_p95", "amplitude_mean_mT")
REMOVED_FRACTION = 0.5  # a source whose error alone the calibration more than halves counts as removed


def headline(stats: dict) -> dict:
    return {k: stats[k] for k in HEADLINE}


def paper_agreement(stats: dict) -> dict:
    """How the paper's 2.9 deg mean and 2.3 deg mode sit against one prediction."""
    return {"mean_deg": PAPER_MEAN_DEG, "mode_deg": PAPER_MODE_DEG,
            "mean_within_0.5_deg": abs(stats["mean_deg"] - PAPER_MEAN_DEG) <= AGREEMENT_DEG,
            "mode_within_0.5_deg": abs(stats["mode_deg"] - PAPER_MODE_DEG) <= AGREEMENT_DEG,
            "inside_bench_band": stats["bench_mean_deg_p05"] <= PAPER_MEAN_DEG <= stats["bench_mean_deg_p95"]}


def agrees(stats: dict) -> bool:
    return all(paper_agreement(stats)[k] for k in ("mean_within_0.5_deg", "mode_within_0.5_deg", "inside_bench_band"))


def budget_summary(budget: dict) -> dict:
    """Top level: the paper's situation (frame corrected from the Fig. 2A arc, no Hall calibration of the twin);
    ``calibrated``: the same after the twin's whole-bench calibration; ``sources``: each source's value, reference and
    error alone."""
    paper, cal = budget["together"]["paper"], budget["together"]["calibrated"]
    sources, cal_sources = {}, {}
    for s in SOURCES:
        alone = budget["alone"].get(s.name)
        sources[s.name] = {"value": budget["values"][s.name], "unit": s.unit, "kind": s.kind, "range": list(s.range),
                           "reference": s.reference, "meaning": s.meaning,
                           "mean_deg_alone": alone["paper"]["mean_deg"] if alone else None,
                           "amplitude_mean_mT_alone": alone["paper"]["amplitude_mean_mT"] if alone else None}
        cal_sources[s.name] = {"mean_deg_alone": alone["calibrated"]["mean_deg"] if alone else None,
                               "amplitude_mean_mT_alone": alone["calibrated"]["amplitude_mean_mT"] if alone else None}
    removed = [n for n in sources if sources[n]["mean_deg_alone"] and cal_sources[n]["mean_deg_alone"] is not None
               and cal_sources[n]["mean_deg_alone"] < REMOVED_FRACTION * sources[n]["mean_deg_alone"]]
    remaining = [n for n in sources if n not in removed and (cal_sources[n]["mean_deg_alone"] or 0) >= 0.01]
    return {**headline(paper), "sources": sources,
            "calibrated": {**headline(cal), "sources": cal_sources, "removed_by_calibration": removed,
                           "remaining_after_calibration": remaining},
            "paper": paper_agreement(paper), "histogram": paper["histogram"],
            "runs": budget["runs"], "seed": budget["seed"], "hall_samples": budget["hall_samples"],
            "n_poses": budget["n_poses"]}


def budget_table(summary: dict) -> tuple[list[str], list[list]]:
    """One row per source (and one for all together): value, kind, the errors alone, before and after."""
    header = ["source", "value", "unit", "kind", "range_lo", "range_hi", "mean_deg_alone", "calibrated_mean_deg_alone",
              "amplitude_mean_mT_alone", "reference"]
    rows = []
    for name, s in summary["sources"].items():
        c = summary["calibrated"]["sources"][name]
        rows.append([name, s["value"], s["unit"], s["kind"], *s["range"], _round(s["mean_deg_alone"]),
                     _round(c["mean_deg_alone"]), _round(s["amplitude_mean_mT_alone"]), s["reference"]])
    rows.append(["all together", "", "", "", "", "", _round(summary["mean_deg"]), _round(summary["calibrated"]["mean_deg"]),
                 _round(summary["amplitude_mean_mT"]), ""])
    return header, rows


def _round(x):
    return "" if x is None else round(float(x), 4)


def budget_figure(summary: dict, path: Path, title: str = "") -> Path:
    """Left: each source's mean angular error alone, before and after the twin's calibration, and all together.
    Right: the pooled error histogram of the paper's situation, with the paper's mean and mode."""
    from matplotlib.figure import Figure

    from twin.studies.figures import save_figure

    fig = Figure(figsize=(13, 6), constrained_layout=True)
    ax, hx = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.4, 1]})
    names = list(summary["sources"])
    before = [summary["sources"][n]["mean_deg_alone"] or 0 for n in names]
    after = [summary["calibrated"]["sources"][n]["mean_deg_alone"] or 0 for n in names]
    y = np.arange(len(names))
    ax.barh(y - 0.2, before, 0.4, label="frame corrected (paper)")
    ax.barh(y + 0.2, after, 0.4, label="after the twin's whole-bench calibration")
    ax.axvline(summary["mean_deg"], color="C0", ls="--", label=f"all together {summary['mean_deg']:.2f} deg")
    ax.axvline(summary["calibrated"]["mean_deg"], color="C1", ls="--",
               label=f"all, calibrated {summary['calibrated']['mean_deg']:.2f} deg")
    ax.set_yticks(y, [f"{n} ({summary['sources'][n]['value']:g} {summary['sources'][n]['unit']})" for n in names])
    ax.invert_yaxis()
    ax.set_xlabel("mean angular error, this source alone (deg)")
    # below the bars, not on them: the largest source's bar reaches the axes' right edge
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=2, fontsize=8, frameon=False)
    counts = np.array(summary["histogram"]["counts"])
    w = summary["histogram"]["bin_deg"]
    hx.bar(np.arange(len(counts)) * w + w / 2, counts, w * 0.9)
    hx.axvline(PAPER_MEAN_DEG, color="k", ls="--", label=f"paper mean {PAPER_MEAN_DEG}")
    hx.axvline(PAPER_MODE_DEG, color="k", ls=":", label=f"paper mode {PAPER_MODE_DEG}")
    hx.axvline(summary["mean_deg"], color="C3", label=f"predicted mean {summary['mean_deg']:.2f}")
    hx.set_xlabel("angular error (deg), pooled over benches and poses")
    hx.set_ylabel(f"poses x benches per {w:g} deg bin")
    hx.set_xlim(0, max(6.0, summary["p95_deg"] * 1.3))
    hx.legend(fontsize=8)
    fig.suptitle(title or "error budget of the octant scan")
    return save_figure(fig, path)


def budget_report(summary: dict, match: list[dict] | None = None) -> str:
    """``budget.md``: the headline next to the paper, the table, and what it would take to match the paper."""
    p, c = summary["paper"], summary["calibrated"]
    lines = ["# Error budget of the octant scan", "",
             f"{summary['runs']} simulated benches x {summary['n_poses']} poses, seed {summary['seed']}, "
             f"{summary['hall_samples']} Hall sample(s) per reading. Method and values: docs/budget.md.", "",
             "| | mean (deg) | mode (deg) | p95 (deg) | per-bench mean 5-95 % (deg) | amplitude (mT) |",
             "|---|---|---|---|---|---|",
             _row("paper (measured, one bench)", PAPER_MEAN_DEG, PAPER_MODE_DEG, None, None, None),
             _row("predicted, frame corrected as the paper", summary["mean_deg"], summary["mode_deg"], summary["p95_deg"],
                  (summary["bench_mean_deg_p05"], summary["bench_mean_deg_p95"]), summary["amplitude_mean_mT"]),
             _row("predicted, after the twin's whole-bench calibration", c["mean_deg"], c["mode_deg"], c["p95_deg"],
                  (c["bench_mean_deg_p05"], c["bench_mean_deg_p95"]), c["amplitude_mean_mT"]), "",
             f"Paper's mean within 0.5 deg: {p['mean_within_0.5_deg']}; mode within 0.5 deg: {p['mode_within_0.5_deg']}; "
             f"paper's mean inside the per-bench band: {p['inside_bench_band']}.", "",
             f"The calibration removes: {', '.join(c['removed_by_calibration']) or 'nothing'}. "
             f"What remains: {', '.join(c['remaining_after_calibration']) or 'nothing'}.", "",
             "![budget](budget.png)", "", "Per source (`budget.csv`, same numbers):", ""]
    header, rows = budget_table(summary)
    lines += ["| " + " | ".join(header[:9]) + " |", "|" + "---|" * 9]
    lines += ["| " + " | ".join(str(x) for x in r[:9]) + " |" for r in rows]
    if match is not None:
        lines += ["", "## What it would take to match the paper", ""] + _match_lines(match)
    return "\n".join(lines) + "\n"


def _row(name, mean, mode, p95, band, amp) -> str:
    f = lambda x: "-" if x is None else f"{x:.2f}"  # noqa: E731
    return (f"| {name} | {f(mean)} | {f(mode)} | {f(p95)} | "
            f"{'-' if band is None else f'{band[0]:.2f}-{band[1]:.2f}'} | {'-' if amp is None else f'{amp:.3f}'} |")


def _value(m: dict) -> str:
    return "-" if m["value"] is None else f"{m['value']:g} {m['unit']}"


def _match_lines(match: list[dict]) -> list[str]:
    ok = [m for m in match if m["agrees"]]
    lines = ["| source | value | in documented range | mean | mode | band | agrees |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {m['source']} | {_value(m)} | {m['in_range']} | {m['mean_deg']:.2f} | "
              f"{m['mode_deg']:.2f} | {m['bench_mean_deg_p05']:.2f}-{m['bench_mean_deg_p95']:.2f} | {m['agrees']} |"
              for m in match]
    inside = [m for m in ok if m["in_range"]]
    if inside:
        verdict = ("Within the documented ranges the paper is matched with "
                   + "; ".join(f"{m['source']} = {_value(m)}" for m in inside) + ".")
    elif ok:
        verdict = ("Only values outside their documented ranges match the paper: "
                   + "; ".join(f"{m['source']} = {_value(m)}" for m in ok) + ".")
    else:
        verdict = "No single value tried (one source changed at a time) matches the paper."
    return lines + ["", verdict]
