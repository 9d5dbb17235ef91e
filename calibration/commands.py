"""The calibration commands of the ``magtwin`` CLI: odmr simulate/fit, nv fit, calibrate fit/plan."""
from __future__ import annotations

import json

import numpy as np

from calibration.errors import DataError
from magtwin.cli import emit


def add_commands(sub, common, parser_class) -> None:
    odmr = sub.add_parser("odmr", help="ODMR spectra: simulate, fit").add_subparsers(
        dest="odmr_command", required=True, parser_class=parser_class)
    p = odmr.add_parser("simulate", help="simulate an NV ODMR spectrum (two Lorentzian dips, shot noise)")
    p.add_argument("--B-nv-mT", nargs=3, type=float, required=True, metavar=("BX", "BY", "BZ"),
                   help="field in the NV frame (z = NV axis), mT")
    _nv_constants(p)
    p.add_argument("--freq-MHz", nargs=3, type=float, default=(2600.0, 3150.0, 0.5), metavar=("START", "STOP", "STEP"))
    p.add_argument("--fwhm-MHz", type=float, default=6.0)
    p.add_argument("--contrast", type=float, default=0.25, help="contrast at zero transverse field")
    p.add_argument("--counts", type=float, default=2e4, help="photons per frequency point (shot noise)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, metavar="SPECTRUM.csv")
    p.set_defaults(func=cmd_odmr_simulate)

    p = odmr.add_parser("fit", help="fit the two lines of a spectrum (CSV freq_MHz,signal)")
    p.add_argument("spectrum")
    _nv_constants(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_odmr_fit)

    nv = sub.add_parser("nv", help="NV orientation").add_subparsers(dest="nv_command", required=True,
                                                                   parser_class=parser_class)
    p = nv.add_parser("fit", help="fit the NV axis from lines at known fields (CSV bx_mT,by_mT,bz_mT,nu1_MHz,nu2_MHz)")
    p.add_argument("points")
    _nv_constants(p)
    p.add_argument("--method", choices=["lines", "paper"], default="lines",
                   help="lines: both lines, exact; paper: |B|-normalised splitting with a free B")
    p.add_argument("--angle", choices=["exact", "paper"], default="exact",
                   help="angle between field and axis: exact, or the paper's arccos|cos dAz cos dAy|")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_nv_fit)

    cal = sub.add_parser("calibrate", help="Hall calibration of the twin").add_subparsers(
        dest="calibrate_command", required=True, parser_class=parser_class)
    p = cal.add_parser("fit", parents=[common], help="fit sensor pose, polarization and Hall offset")
    p.add_argument("data", help="CSV q1..q6 (rad), bx_mT, by_mT, bz_mT (sensor frame)")
    p.add_argument("--gain", action="store_true", help="also fit a 3x3 Hall gain/cross-axis matrix")
    p.add_argument("--out", required=True, metavar="CAL.toml")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_calibrate_fit)

    p = cal.add_parser("plan", parents=[common], help="a collision-free trajectory that identifies the calibration")
    p.add_argument("--noise-mT", type=float, default=0.1, help="Hall noise RMS (default 0.1)")
    p.add_argument("--out", metavar="PLAN.json")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_calibrate_plan)


def _nv_constants(p) -> None:
    p.add_argument("--D-GHz", type=float, default=2.870, help="zero-field splitting (default 2.870)")
    p.add_argument("--Pi-MHz", type=float, default=0.0, help="strain splitting Pi (default 0)")
    p.add_argument("--gamma-GHz-per-T", type=float, default=28.03)


def cmd_odmr_simulate(args) -> int:
    from calibration.nv import simulate_spectrum, transition_frequencies
    from twin.io import write_csv

    start, stop, step = args.freq_MHz
    if not (step > 0 and stop > start):
        raise DataError(f"--freq-MHz needs START < STOP and STEP > 0, got {start} {stop} {step}")
    f = np.arange(start, stop + step / 2, step) * 1e6
    B = np.array(args.B_nv_mT) * 1e-3
    y = simulate_spectrum(B, f, D=args.D_GHz * 1e9, Pi=args.Pi_MHz * 1e6, gamma=args.gamma_GHz_per_T * 1e9,
                          fwhm_Hz=args.fwhm_MHz * 1e6, C0=args.contrast, counts=args.counts,
                          rng=np.random.default_rng(args.seed))
    write_csv(args.out, ["freq_MHz", "signal"], [[round(fi / 1e6, 6), round(yi, 8)] for fi, yi in zip(f, y)])
    nu = transition_frequencies(B, args.D_GHz * 1e9, args.Pi_MHz * 1e6, args.gamma_GHz_per_T * 1e9) / 1e6
    print(f"true lines {nu[0]:.4f} and {nu[1]:.4f} MHz; {len(f)} points written to {args.out}")
    return 0


def cmd_odmr_fit(args) -> int:
    from calibration.nv import field_magnitude, polar_angle
    from calibration.odmr_fit import fit_resonances, read_spectrum

    f, y = read_spectrum(args.spectrum)
    fit = fit_resonances(f, y)
    D, Pi, g = args.D_GHz * 1e9, args.Pi_MHz * 1e6, args.gamma_GHz_per_T * 1e9
    out = {"nu1_MHz": fit.nu_Hz[0] / 1e6, "nu2_MHz": fit.nu_Hz[1] / 1e6, "sigma_nu1_MHz": fit.sigma_Hz[0] / 1e6,
           "sigma_nu2_MHz": fit.sigma_Hz[1] / 1e6, "fwhm_MHz": (fit.fwhm_Hz / 1e6).tolist(),
           "B_mT": float(field_magnitude(*fit.nu_Hz, D, Pi, g) * 1e3)}
    if Pi == 0:
        out["theta_deg"] = float(np.degrees(polar_angle(*fit.nu_Hz, D)))
    return emit(args, out, f"nu1 = {out['nu1_MHz']:.4f} +- {out['sigma_nu1_MHz']:.4f} MHz, nu2 = "
                f"{out['nu2_MHz']:.4f} +- {out['sigma_nu2_MHz']:.4f} MHz; |B| = {out['B_mT']:.4f} mT"
                + (f", theta = {out['theta_deg']:.2f} deg" if "theta_deg" in out else ""))


def read_nv_points(path):
    from calibration.nv import field_magnitude
    from calibration.odmr_fit import read_csv_columns

    cols = read_csv_columns(path, ["bx_mT", "by_mT", "bz_mT", "nu1_MHz", "nu2_MHz"])
    B = np.column_stack([cols["bx_mT"], cols["by_mT"], cols["bz_mT"]]) * 1e-3
    nu = np.column_stack([cols["nu1_MHz"], cols["nu2_MHz"]]) * 1e6
    from_lines = field_magnitude(nu[:, 0], nu[:, 1])
    given = np.linalg.norm(B, axis=1)
    if np.median(given) > 0 and np.median(from_lines / np.maximum(given, 1e-30)) > 100:
        raise DataError(f"{path}: the field columns look like tesla (median |B| {np.median(given) * 1e3:.3g} "
                        f"'mT', the lines say {np.median(from_lines) * 1e3:.3g} mT): bx_mT, by_mT, bz_mT must be in mT")
    if np.median(nu) < 1e8:
        raise DataError(f"{path}: nu1_MHz / nu2_MHz look like GHz (median {np.median(nu) / 1e6:.4g}): give MHz")
    return B, nu


def cmd_nv_fit(args) -> int:
    from calibration.nv_fit import fit_nv_axis

    B, nu = read_nv_points(args.points)
    fit = fit_nv_axis(B, nu, D=args.D_GHz * 1e9, Pi=args.Pi_MHz * 1e6, gamma=args.gamma_GHz_per_T * 1e9,
                      method=args.method, angle=args.angle)
    out = {"alpha_y_deg": float(np.degrees(fit.alpha_y)), "alpha_z_deg": float(np.degrees(fit.alpha_z)),
           "sigma_alpha_y_deg": float(np.degrees(fit.sigma_alpha_y)),
           "sigma_alpha_z_deg": float(np.degrees(fit.sigma_alpha_z)), "B_mT": fit.B_T * 1e3,
           "field_scale": fit.scale, "axis": fit.axis.tolist(),
           "polar_angles_deg": np.degrees(fit.polar_angles).round(4).tolist(),
           "residuals_MHz": (fit.residuals_Hz / 1e6).round(5).tolist(), "method": fit.method, "angle": fit.angle,
           "convention": "n = (cos az cos ay, sin az cos ay, -sin ay), sign chosen with alpha_y in [0, 90] deg"}
    return emit(args, out, f"NV axis alpha_y = {out['alpha_y_deg']:.2f} +- {out['sigma_alpha_y_deg']:.2f} deg, "
                f"alpha_z = {out['alpha_z_deg']:.2f} +- {out['sigma_alpha_z_deg']:.2f} deg; |B| scale {fit.scale:.4f}")


def read_hall_data(path):
    from calibration.odmr_fit import read_csv_columns

    cols = read_csv_columns(path, [*(f"q{i}" for i in range(1, 7)), "bx_mT", "by_mT", "bz_mT"])
    Q = np.column_stack([cols[f"q{i}"] for i in range(1, 7)])
    b = np.column_stack([cols["bx_mT"], cols["by_mT"], cols["bz_mT"]]) * 1e-3
    return Q, b


def cmd_calibrate_fit(args) -> int:
    from magtwin.cli import setup_from_args

    from calibration.calfile import write_calibration
    from calibration.hall_fit import fit_hall
    from twin.twin import Twin

    twin = Twin(setup_from_args(args))
    Q, b = read_hall_data(args.data)
    twin.validate_joints(Q)
    cal = fit_hall(twin, Q, b, with_gain=args.gain)
    path = write_calibration(args.out, twin, cal, source=str(args.data))
    report = {"values": cal.values, "sigmas": cal.sigmas, "condition_number": cal.condition_number,
              "residual_rms_before_mT": cal.residual_rms_before_T * 1e3,
              "residual_rms_after_mT": cal.residual_rms_after_T * 1e3, "n_points": cal.n_points,
              "warnings": cal.warnings, "calibration_file": str(path)}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        v, s = cal.values, cal.sigmas
        print(f"sensor offset ({v['dx_m'] * 1e3:.2f}, {v['dy_m'] * 1e3:.2f}, {v['dz_m'] * 1e3:.2f}) mm "
              f"+- ({s['dx_m'] * 1e3:.2f}, {s['dy_m'] * 1e3:.2f}, {s['dz_m'] * 1e3:.2f}); rotation about world x, y, z "
              f"({np.degrees(v['rot_x_rad']):.2f}, {np.degrees(v['rot_y_rad']):.2f}, {np.degrees(v['rot_z_rad']):.2f}) deg; "
              f"polarization x{v['polarization_scale']:.4f} +- {s['polarization_scale']:.4f}; residual "
              f"{report['residual_rms_before_mT']:.3f} -> {report['residual_rms_after_mT']:.3f} mT RMS; written to {path}")
        for w in cal.warnings:
            print(f"warning: {w}")
    return 0


def cmd_calibrate_plan(args) -> int:
    from magtwin.cli import setup_from_args

    from calibration.trajectory import calibration_trajectory
    from calibration.hall_fit import predicted_sigmas
    from twin.sequence import plan_sequence
    from twin.twin import Twin

    twin = Twin(setup_from_args(args))
    stops = calibration_trajectory(twin)
    Q = np.array([s.q for s in stops if s.q is not None])
    sig = predicted_sigmas(twin, Q, args.noise_mT * 1e-3)
    out = {"n_poses": len(Q), "n_candidates": len(stops), "noise_mT": args.noise_mT,
           "predicted_sigma": {"position_mm": [sig[k] * 1e3 for k in ("dx_m", "dy_m", "dz_m")],
                               "rotation_deg": [float(np.degrees(sig[k])) for k in ("rot_x_rad", "rot_y_rad", "rot_z_rad")],
                               "polarization_scale": sig["polarization_scale"],
                               "offset_mT": [sig[k] * 1e3 for k in ("offset_x_T", "offset_y_T", "offset_z_T")]}}
    if args.out:
        plan = plan_sequence(twin, stops)
        plan.save(args.out)
        out["plan_waypoints"] = len(plan.waypoints) - 1
    ps = out["predicted_sigma"]
    return emit(args, out, f"{len(Q)} poses; predicted sigmas: position {np.round(ps['position_mm'], 3)} mm, "
                f"rotation {np.round(ps['rotation_deg'], 3)} deg, polarization {ps['polarization_scale']:.4f}, "
                f"offset {np.round(ps['offset_mT'], 4)} mT" + (f"; plan written to {args.out}" if args.out else ""))
