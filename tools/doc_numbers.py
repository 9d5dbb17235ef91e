"""The numbers the docs quote, each rendered from the record of a real run under ``docs/figures/``.

A doc holds them between ``<!-- numbers: NAME -->`` and ``<!-- end of numbers -->``; ``tools/make_figures.py``
measures (``--budget``, ``--placement``, ``--bench``: the records ``budget.json``, ``placement.json`` and
``bench.json``; the rehearsal always, ``rehearsal.json``) and rewrites every block from its record, and
``tests/test_docs.py`` fails when a block is not what its record renders. So a number a doc quotes is a measured
one, of the version that measured it, or the test says which block to make again.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"
START, END = "<!-- numbers: {name} -->", "<!-- end of numbers -->"


def records() -> dict:
    """Every record under docs/figures (name -> parsed JSON)."""
    return {p.stem: json.loads(p.read_text()) for p in sorted(FIGURES.glob("*.json"))}


def _speed(record: dict) -> str:
    s = record["speed_ref"]
    return f"on a machine whose `speed_ref` read {s:g} (the goals assume 33: times here are {s / 33:.2f} of theirs)"


# --- budget.md ------------------------------------------------------------------------------------------------

def _case(rec: dict, name: str) -> dict:
    return rec["budget"]["cases"][name]["summary"]


def budget_paper(rec: dict) -> str:
    s = _case(rec, "free_1")
    c = s["calibrated"]
    top = next(m for m in s["paper"].get("to_match", []) if m["source"].startswith("every source"))
    rows = ["| | mean (deg) | mode (deg) | p95 (deg) | per-bench means 5-95 % (deg) |", "|---|---|---|---|---|",
            "| paper, measured (one bench) | 2.9 | 2.3 | - | - |",
            f"| predicted, frame corrected as the paper | {s['mean_deg']:.2f} | {s['mode_deg']:.2f} | "
            f"{s['p95_deg']:.2f} | {s['bench_mean_deg_p05']:.2f}-{s['bench_mean_deg_p95']:.2f} |",
            f"| predicted, after the twin's whole-bench calibration | {c['mean_deg']:.2f} | {c['mode_deg']:.2f} | "
            f"{c['p95_deg']:.2f} | {c['bench_mean_deg_p05']:.2f}-{c['bench_mean_deg_p95']:.2f} |"]
    text = (f"The predicted mode is {s['mode_deg']:.2f} deg against the paper's 2.3 deg "
            f"({abs(2.3 - s['mode_deg']):.2f} deg off); every source at the top of its range together gives mean "
            f"{top['mean_deg']:.2f} deg and mode {top['mode_deg']:.2f} deg.")
    return "\n".join(rows) + "\n\n" + text


def budget_calibrated(rec: dict) -> str:
    rows = ["| scene, Hall samples | frame corrected as the paper | after the whole-bench calibration | p95 | "
            "per-bench means |", "|---|---|---|---|---|"]
    for name, label in (("free_1", "free, 1"), ("free_16", "free, 16"), ("confocal_16", "confocal, 16")):
        s = _case(rec, name)
        c = s["calibrated"]
        rows.append(f"| {label} | {s['mean_deg']:.2f} | {c['mean_deg']:.2f} | {c['p95_deg']:.2f} | "
                    f"{c['bench_mean_deg_p05']:.2f}-{c['bench_mean_deg_p95']:.2f} |")
    c16 = _case(rec, "free_16")["calibrated"]
    alone = c16["sources"]
    text = (f"({rec['budget']['cases']['free_16']['summary'].get('runs', 30)} benches each, seed 0; "
            f"`{rec['budget']['command']}`.) At 16 samples the Hall noise and LSB alone leave "
            f"{alone['hall_noise']['mean_deg_alone']:.2f} deg of the {c16['mean_deg']:.2f}, the arm's repeatability "
            f"{alone['repeatability']['mean_deg_alone']:.2f} deg.")
    return "\n".join(rows) + "\n\n" + text


def rehearsal_accuracy(rec: dict) -> str:
    h = rec["rehearsal"]["headline"]
    return (f"The default rehearsal simulates a real bench (every source drawn from the seed, `--bench real`): it "
            f"measures {h['octant_mean_deg']} deg over the confocal octant at 5 mT, inside the predicted band of "
            f"per-bench means {h['expected_band_deg'][0]}-{h['expected_band_deg'][1]} deg (mean "
            f"{h['expected_mean_deg']}).")


# --- placement.md ---------------------------------------------------------------------------------------------

def placement(rec: dict) -> str:
    p = rec["placement"]
    s, best = p["summary"], p["summary"]["best"]
    stages = s.get("seconds", {})
    timing = ", ".join(f"{k} {v:.0f} s" for k, v in stages.items()) if isinstance(stages, dict) else ""
    scaled = p["seconds"] * 33 / p["speed_ref"]
    rows = ["| | |", "|---|---|",
            f"| setups | {s['n_setups']} |",
            f"| time | {p['seconds'] / 60:.1f} min{(' (' + timing + ')') if timing else ''}, {_speed(p)}: "
            f"**{scaled / 60:.1f} min at speed 33** |",
            f"| best | base at ({best['base_xy_mm'][0]:.0f}, {best['base_xy_mm'][1]:.0f}) mm, yaw "
            f"{best['base_yaw_deg']:.1f} deg, {best['magnet']}: **{100 * best['coverage']:.1f} %** |",
            f"| as given | **{100 * s['default_coverage']:.1f} %** |",
            f"| gain | {100 * (best['coverage'] - s['default_coverage']):+.1f} points |"]
    return f"`{p['command']}` (seed 0):\n\n" + "\n".join(rows)


# --- ik.md and planning.md ------------------------------------------------------------------------------------

def ik_speed(rec: dict) -> str:
    b = rec["bench"]
    k = b["ik_success"]
    scale = 33 / b["speed_ref"]
    rows = ["| | median | p95 |", "|---|---|---|",
            f"| all branches, joint limits applied: the {k['engine']} engine (section 8) | {k['median_ms']:.2f} ms | "
            f"{k['p95_ms']:.2f} ms |",
            f"| the same on the numpy path, in the same run | {k['numpy_path']['median_ms']:.2f} ms | "
            f"{k['numpy_path']['p95_ms']:.2f} ms |",
            f"| then the collision filtering | {k['with_collision_filtering']['median_ms']:.2f} ms | "
            f"{k['with_collision_filtering']['p95_ms']:.2f} ms |",
            f"| the chosen pose (`PoseIK.solve`) | {k['chosen_pose']['median_ms']:.2f} ms | "
            f"{k['chosen_pose']['p95_ms']:.2f} ms |",
            f"| multi-seed mink (the path before the closed form) | {k['mink_path']['median_ms']:.2f} ms | "
            f"{k['mink_path']['p95_ms']:.2f} ms |"]
    text = (f"{k['n']} FK-made targets, one per call, {_speed(b)}. Scaled to 33, the engine's figures are "
            f"{k['median_ms'] * scale:.2f} ms median and {k['p95_ms'] * scale:.2f} ms p95. Batch: "
            f"{k['batch_targets_per_s']:,.0f} targets per second with the {k['engine']} engine, "
            f"{k['numpy_path']['batch_targets_per_s']:,.0f} on numpy. Success: {100 * k['success_rate']:.1f} % of "
            f"the FK-made targets have their own configuration among the branches.")
    return "\n".join(rows) + "\n\n" + text


def plan_time(rec: dict) -> str:
    b = rec["bench"]
    p = b["plan_time"]
    rows = ["| planner | success (1 s) | median where the straight line collides | p95 there |", "|---|---|---|---|"]
    for key, label in (("default", f"roadmap, cold cache (built in {p['roadmap_build_s']:.1f} s apart)"),
                       ("default_warm", f"roadmap, after {p['n']} earlier queries"),
                       ("RRTConnect", "RRTConnect"), ("LBKPIECE1", "LBKPIECE1")):
        r = p[key]
        rows.append(f"| {label} | {r['success_rate']:.3g} | {r['median_ms_when_the_straight_line_collides']:.1f} ms | "
                    f"{r['p95_ms_when_the_straight_line_collides']:.1f} ms |")
    scaled = p["default"]["median_ms_when_the_straight_line_collides"] * 33 / b["speed_ref"]
    text = (f"{p['n']} random pairs of free configurations ({p['n'] - p['straight_line_free']} where the straight "
            f"line collides), {_speed(b)}: the roadmap's median there is {scaled:.1f} ms at speed 33, "
            f"{p['default']['ratio_to_RRTConnect']:.1f} times faster than RRTConnect in the same run.")
    return "\n".join(rows) + "\n\n" + text


# --- nv.md ----------------------------------------------------------------------------------------------------

def track(rec: dict) -> str:
    t = rec["track"]["track"]
    rows = ["| scene, D (deg^2/s) | tracker mean (p95) | hold | re-fit | tracker / hold | steps | median field | "
            "median move |", "|---|---|---|---|---|---|---|---|"]
    for key, r in t.items():
        scene, D = key.split("_D")
        rows.append(f"| {scene}, {D} | {r['mean_angle_deg']:.2f} ({r['p95_angle_deg']:.2f}) deg | "
                    f"{r['hold_mean_angle_deg']:.2f} deg | {r['refit_mean_angle_deg']:.2f} deg | "
                    f"{r['improvement_over_hold']:.2f}x better | {r['n_steps']} | {r['field_mT_median']:.0f} mT | "
                    f"{r['move_s_median']:.2f} s |")
    return (f"`{rec['track']['command']}` (seed 0, ODMR 2 s, 0.2 MHz, 5-20 mT; the three strategies against the same "
            f"NV in one run):\n\n" + "\n".join(rows))


def session(rec: dict) -> str:
    r = rec["session"]
    s = r["summary"]
    axes = max(site["axis_error_deg"] for site in s["sites"])
    fields = max(site["field_angle_deg"] for site in s["sites"])
    return (f"`{r['command']}` (confocal, 5 mT, seed 0): every axis within {axes:.2f} deg of the hidden one, every "
            f"final field within {fields:.2f} deg of its axis, order {' '.join(s['order'])} with {s['motion_s']:.1f} s "
            f"of motion between sites against {s['listed_order_motion_s']:.1f} s in the listed order; "
            f"{s['arm_s_total']:.0f} s of arm time in all; {r['seconds']:.0f} s of computation, {_speed(r)}.")


def motion(rec: dict) -> str:
    m = rec["bench"]["motion"]
    parts = [f"{scene}: {m[scene]['rest_to_rest_arm_s']:.0f} s of arm time in the meander stopping at every via "
             f"point, {m[scene]['arm_s']:.0f} s in the least-time tour with one motion per segment "
             f"({m[scene]['ratio']:.2f}x)" for scene in ("free", "confocal")]
    return (f"`tools/bench.py motion` (the 10-degree octant at 5 mT, {m['free']['targets']} and "
            f"{m['confocal']['targets']} targets, on the simulated arm with sag correction and settling, one run): "
            + "; ".join(parts) + ".")


def command_times(rec: dict) -> str:
    def minutes(seconds: float) -> str:
        return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"

    budget = rec["budget"]["cases"]
    track_ = rec["track"]["track"]
    build = rec["bench"]["scene_build"]
    rows = ["| command | took | on |", "|---|---|---|",
            f"| `{rec['rehearsal']['command']}` | {minutes(rec['rehearsal']['seconds']['rehearse'])} | the default "
            f"experiment |",
            f"| `magtwin scene build assets/scenes/confocal.toml` | {minutes(build['cold_s'])} with an empty cache, "
            f"{minutes(build['cached_s'])} from it | 12 parts |",
            f"| `magtwin budget --runs 30` | {minutes(budget['free_16']['seconds'])} on two workers | the free octant at 5 mT, 10-degree grid |",
            f"| `{rec['placement']['command']}` | {minutes(rec['placement']['seconds'])} | 140 setups |",
            f"| `magtwin track --duration-s 600` | {minutes(track_['confocal_D0.1']['wall_s'])} | the confocal bench, "
            f"D = 0.1 deg^2/s, three strategies |",
            f"| `{rec['session']['command']}` | {minutes(rec['session']['seconds'])} | five sites |"]
    return "\n".join(rows) + f"\n\nOn 2 cores, {_speed(rec['placement'])}."


BLOCKS = {  # name -> (the doc it is in, its renderer, the records it needs)
    "command-times": ("docs/conventions.md", command_times, ("rehearsal", "budget", "placement", "track", "session",
                                                             "bench")),
    "motion": ("docs/planning.md", motion, ("bench",)),
    "track": ("docs/nv.md", track, ("track",)),
    "session": ("docs/nv.md", session, ("session",)),
    "budget-paper": ("docs/budget.md", budget_paper, ("budget",)),
    "budget-calibrated": ("docs/budget.md", budget_calibrated, ("budget",)),
    "rehearsal-accuracy": ("docs/budget.md", rehearsal_accuracy, ("rehearsal",)),
    "placement": ("docs/placement.md", placement, ("placement",)),
    "ik-speed": ("docs/ik.md", ik_speed, ("bench",)),
    "plan-time": ("docs/planning.md", plan_time, ("bench",)),
}


def block(name: str, rec: dict) -> str:
    """The whole block ``name`` (its markers included), rendered from the records ``rec``."""
    return f"{START.format(name=name)}\n{BLOCKS[name][1](rec)}\n{END}"


def _span(text: str, name: str) -> tuple[int, int]:
    start = text.index(START.format(name=name))
    return start, text.index(END, start) + len(END)


def rewrite(rec: dict, root: Path = ROOT) -> list[str]:
    """Every block whose records are there, rewritten in its doc; the names rewritten."""
    done = []
    for name, (doc, _, needs) in BLOCKS.items():
        if not all(n in rec for n in needs):
            continue
        path = root / doc
        text = path.read_text()
        a, b = _span(text, name)
        path.write_text(text[:a] + block(name, rec) + text[b:])
        done.append(name)
    return done


def stale(rec: dict | None = None, root: Path = ROOT) -> list[str]:
    """The blocks that are not what their records render (or have no record, or are missing from their doc)."""
    rec = records() if rec is None else rec
    out = []
    for name, (doc, _, needs) in BLOCKS.items():
        text = (root / doc).read_text()
        if START.format(name=name) not in text or not all(n in rec for n in needs):
            out.append(f"{doc}: block {name!r} (or its record {', '.join(needs)}.json) is missing")
        elif text[slice(*_span(text, name))] != block(name, rec):
            out.append(f"{doc}: block {name!r} is not what docs/figures/{needs[0]}.json renders")
    return out


def unmarked(root: Path = ROOT) -> list[str]:
    """Blocks in the docs that no renderer makes (a name typed by hand)."""
    found = []
    for doc in sorted((root / "docs").rglob("*.md")):
        for name in re.findall(r"<!-- numbers: ([\w-]+) -->", doc.read_text()):
            if name not in BLOCKS:
                found.append(f"{doc.relative_to(root)}: {name}")
    return found
