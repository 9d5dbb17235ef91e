"""The rehearsal's report for people (``report.md``): every number from the summary, next to the paper's."""
from __future__ import annotations

PAPER = {"angle_error_deg_mean": 2.9, "angle_error_deg_mode": 2.3, "similarity": 0.95, "nv_sigma_deg": 0.7,
         "alpha_y_offset_deg": 15.0}


def number_or_na(x, digits=2) -> str:
    """``x`` to ``digits`` decimals, or n/a for a number a run did not make (None)."""
    return "n/a" if x is None else f"{x:.{digits}f}"


def _expected_rows(expected: dict) -> list[str]:
    """The error budget's expected accuracy after calibration (docs/budget.md section 5)."""
    rows = []
    for key, what in (("this_bench", "this simulated bench's error sources"),
                      ("real_bench", "a real bench's documented error sources")):
        e = expected.get(key)
        if e:
            rows.append(f"| mean angular error, expected from the error budget with {what} (deg) | {number_or_na(e['mean_deg'])} "
                        f"(benches {number_or_na(e['bench_mean_deg_p05'])}-{number_or_na(e['bench_mean_deg_p95'])}, p95 "
                        f"{number_or_na(e['p95_deg'])}) | `magtwin budget` |")
    return rows


def _bench_line(c: dict) -> str:
    if c.get("bench") == "ideal":
        return ("Simulated bench: **ideal** (an exact arm and magnet; only the sensor pose and the polarization are "
                "off). A lab's bench has more: `magtwin rehearse --bench real`.")
    return ("Simulated bench: **real** (every documented error source of `docs/budget.md` section 2 drawn from the "
            "seed: magnetisation direction, holder, joint zeros, link lengths, repeatability, Hall gains and "
            "cross-axis, temperature drift). \"Measured\" means the simulated Hall sensor's reading.")


def report_markdown(s: dict) -> str:
    c, sc, nv, f = s["calibration"], s["scan"], s["nv"], s["final"]
    t = s["experiment"]["targets"]
    lines = [f"# magtwin rehearsal: {s['experiment']['experiment']['name']}", "",
             f"Scene `{s['experiment']['experiment']['scene']}`, seed {s['experiment']['experiment']['seed']}, "
             f"{s['seconds']:.0f} s. Every number here is also in `summary.json`.", "", _bench_line(c), "",
             "## 1. Calibration (paper Fig. 2A, and the whole bench)", "",
             f"{c['n_poses']} poses of the designed trajectory; {len(c.get('identified', []))} parameters identified "
             f"and fitted, {len(c.get('held', []))} held at nominal (the data cannot separate them), the rest "
             f"degenerate (`docs/calibration.md` section 3).", "",
             "| quantity | fitted | true (bench) | paper |", "|---|---|---|---|",
             f"| alpha_y offset (deg) | {number_or_na(c['rotation_offset_deg'][1])} +- {number_or_na(c['rotation_sigma_deg'][1])} | "
             f"{number_or_na(c['rotation_true_deg'][1])} | {PAPER['alpha_y_offset_deg']:g} |",
             f"| alpha_z offset (deg) | {number_or_na(c['rotation_offset_deg'][2])} +- {number_or_na(c['rotation_sigma_deg'][2])} | "
             f"{number_or_na(c['rotation_true_deg'][2])} | non-zero, varying |",
             f"| sensor position offset (mm) | {_vec(c['position_offset_mm'])} | {_vec(c['position_true_mm'])} | - |",
             f"| polarization scale | {number_or_na(c['polarization_scale'], 4)} | {number_or_na(c['polarization_true'], 4)} | - |",
             f"| moment off the magnet axis (deg) | {number_or_na(c.get('moment_tilt_deg'))} | "
             f"{number_or_na(c.get('moment_tilt_true_deg'))} | - |",
             f"| residual RMS (mT) | {number_or_na(c['residual_rms_before_mT'], 3)} -> {number_or_na(c['residual_rms_after_mT'], 3)} | - | - |",
             "", "The sensor position absorbs what the held parameters (some link offsets, a joint zero) do at "
             "these poses: it is the position that predicts the field, not only the chip's.",
             "", "![calibration](calibration.png)", "",
             "## 2. Octant scan with collision-free field design (Fig. 2B, 3A-E)", "",
             f"Grid: alpha_y and alpha_z 0-90 deg in {t['step_deg']:g} deg steps, {sc['n_targets']} targets at "
             f"{t['field_mT']:g} mT; each pose measured open loop with {s['experiment']['noise']['hall_samples']}-sample "
             f"Hall readings.", "",
             "| quantity | rehearsal | paper |", "|---|---|---|",
             f"| coverage (of the octant's solid angle), axis-aligned poses | {number_or_na(100 * sc['coverage']['axis'], 0)} % | limited subset |",
             f"| coverage (of the octant's solid angle), auto (axis + field-IK) | {number_or_na(100 * sc['coverage']['auto'], 0)} % | - |",
             f"| mean angular error, measured (deg) | {number_or_na(sc['angle_error_deg_mean'])} | "
             f"{PAPER['angle_error_deg_mean']} (after its Fig. 2A frame correction, no twin calibration) |",
             *_expected_rows(sc.get("expected_accuracy") or {}),
             f"| mean similarity S | {number_or_na(sc['similarity_mean'], 3)} | {PAPER['similarity']} (one example) |",
             "", "![design](design.png)", "",
             "## 3. NV orientation (Fig. 4F-G)", "",
             "| run | ODMR points | error vs truth (deg) | 1-sigma (deg) |", "|---|---|---|---|"]
    for name in ("trajectory_1", "trajectory_2", "adaptive"):
        r = nv[name]
        pts = r.get("n_poses", r.get("n_points"))
        amb = " (ambiguous)" if r.get("ambiguous") else ""
        lines.append(f"| {name.replace('_', ' ')} | {pts} | {number_or_na(r.get('error_deg'))}{amb} | {number_or_na(r.get('sigma_deg'))} |")
    lines += ["", "Paper: six poses, alpha_z = 64.1 +- 0.4 deg, alpha_y = 97.6 +- 0.7 deg (no truth to compare).", "",
              "![nv](nv.png)", "",
              f"## 4. Final pose: {t['final_field_mT']:g} mT along the fitted NV axis", "",
              "| quantity | open loop | after the NV finish |", "|---|---|---|",
              f"| angle between the field and the true NV axis (deg) | {number_or_na((f.get('open_loop') or {}).get('angle_to_nv_axis_deg'))} "
              f"| {number_or_na(f.get('angle_to_nv_axis_deg'))} |",
              f"| magnitude error (mT) | {number_or_na((f.get('open_loop') or {}).get('magnitude_error_mT'), 3)} | "
              f"{number_or_na(f.get('magnitude_error_mT'), 3)} |",
              f"| uncertainty of the fitted NV axis, 1 sigma (deg) | {number_or_na(nv['adaptive'].get('sigma_deg'))} | "
              f"{number_or_na((f.get('finish') or {}).get('sigma_deg'))} |", "",
              "The NV finish (`calibration.nv.finish`) probes fields 30 deg around the axis and refits it from the "
              "NV's own lines; it turns the field only when the misalignment it sees is significant, and corrects "
              "the magnitude from the lines' absolute |B|.", "", *_across_sample_lines(f.get("across_sample"))]
    return "\n".join(lines)


def _across_sample_lines(a: dict | None) -> list[str]:
    """The final field across the diamond (``twin.field.quality``): what one magnet leaves of a uniform field."""
    if not a:
        return []
    return ["### Across the sample", "",
            f"Over a {a['sample_size_mm']:g} mm diamond centred on the NV the true field strays by "
            f"{number_or_na(a['spread_mT'], 4)} mT and {number_or_na(a['spread_angle_deg'], 3)} deg (gradient |G| = "
            f"{number_or_na(a['gradient_norm_mT_per_mm'], 4)} mT/mm), broadening an ensemble's ODMR line along the NV "
            f"axis by {number_or_na(a['odmr_broadening_MHz'], 3)} MHz. A second arm can cancel the gradient "
            f"(`docs/two_arms.md`).", ""]


def _vec(v) -> str:
    return "n/a" if v is None else "(" + ", ".join(f"{x:.2f}" for x in v) + ")"


def headline(s: dict) -> dict:
    """The numbers the README and the tutorial quote from a rehearsal's summary, rounded as they are shown."""
    c, sc, nv, f = s["calibration"], s["scan"], s["nv"]["adaptive"], s["final"]
    e = (sc.get("expected_accuracy") or {}).get("this_bench") or {}
    r2 = lambda x: None if x is None else round(float(x), 2)  # noqa: E731
    return {"bench": c["bench"], "calibration_poses": c["n_poses"], "parameters_identified": len(c["identified"]),
            "alpha_y_offset_deg": r2(c["rotation_offset_deg"][1]), "alpha_y_true_deg": r2(c["rotation_true_deg"][1]),
            "moment_tilt_deg": r2(c["moment_tilt_deg"]), "moment_tilt_true_deg": r2(c["moment_tilt_true_deg"]),
            "residual_before_mT": round(c["residual_rms_before_mT"], 3), "residual_after_mT": round(c["residual_rms_after_mT"], 3),
            "octant_targets": sc["n_targets"], "octant_step_deg": sc.get("step_deg"),
            "coverage_auto_pct": round(100 * sc["coverage"]["auto"]),
            "coverage_axis_pct": round(100 * sc["coverage"]["axis"]), "octant_mean_deg": r2(sc["angle_error_deg_mean"]),
            "expected_mean_deg": r2(e.get("mean_deg")), "expected_band_deg": [r2(e.get("bench_mean_deg_p05")),
                                                                              r2(e.get("bench_mean_deg_p95"))],
            "nv_points": nv["n_points"], "nv_error_deg": r2(nv["error_deg"]),
            "final_open_loop_deg": r2((f.get("open_loop") or {}).get("angle_to_nv_axis_deg")),
            "final_deg": r2(f.get("angle_to_nv_axis_deg")), "final_magnitude_error_mT": r2(f.get("magnitude_error_mT")),
            "final_open_loop_magnitude_error_mT": r2((f.get("open_loop") or {}).get("magnitude_error_mT")),
            "final_move_scatter_mT": r2((f.get("finish") or {}).get("move_scatter_mT"))}


def headline_markdown(h: dict) -> str:
    """The headline as a table (the tutorial includes it; the README holds the same rows)."""
    band = h["expected_band_deg"]
    rows = [("simulated bench", h["bench"]),
            ("calibration", f"{h['calibration_poses']} designed poses, {h['parameters_identified']} parameters fitted; "
                            f"alpha_y offset {h['alpha_y_offset_deg']} deg (true {h['alpha_y_true_deg']}), moment "
                            f"{h['moment_tilt_deg']} deg off the magnet axis (true {h['moment_tilt_true_deg']}), "
                            f"residual {h['residual_before_mT']} -> {h['residual_after_mT']} mT"),
            ("octant at 5 mT, confocal scene", f"{h['octant_targets']} targets ({h['octant_step_deg']:g} deg grid), "
                                               f"{h['coverage_auto_pct']} % covered (axis-aligned poses alone "
                                               f"{h['coverage_axis_pct']} %)"),
            ("octant, measured open loop", f"mean {h['octant_mean_deg']} deg (the error budget expects "
                                           f"{h['expected_mean_deg']}, benches {band[0]}-{band[1]})"),
            ("NV axis", f"{h['nv_error_deg']} deg from the truth after {h['nv_points']} adaptive ODMR points"),
            ("final field along the NV", f"{h['final_open_loop_deg']} deg open loop, {h['final_deg']} deg after the NV "
                                         f"finish; |B| {h['final_open_loop_magnitude_error_mT']} and "
                                         f"{h['final_magnitude_error_mT']} mT off, each one draw of a move's "
                                         f"{h['final_move_scatter_mT']} mT scatter")]
    return "\n".join(["| | |", "|---|---|", *(f"| {a} | {b} |" for a, b in rows)]) + "\n"
