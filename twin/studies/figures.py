"""PNG figures, drawn with matplotlib's object API (``Figure`` with its own canvas): no display needed, and
no global backend is changed for whoever imports this (a notebook keeps its own)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from twin.core.io import scratch_file
from twin.design.methods import ORDER
from twin.studies.scan import ScanResult


def _subplots(*args, **kw):
    fig = Figure(figsize=kw.pop("figsize", None), constrained_layout=kw.pop("constrained_layout", True))
    return fig, fig.subplots(*args, **kw)


def save_figure(fig, path: Path | str) -> Path:
    """Write the PNG through a temporary file in the same folder, so a failure leaves no partial image."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with scratch_file(path.parent, f".{path.stem}.", ".png.tmp") as tmp:
        fig.savefig(tmp, dpi=90, format="png")
        tmp.replace(path)
    return path


def scan_figure(result: ScanResult, path: Path) -> Path:
    """Designed and achieved Bx, By, Bz over (alpha_y, alpha_z) as image panels, unreachable points marked
    with a red x, and the angular-error histogram (the seed paper's Fig. 2B)."""
    ay, az = np.degrees(result.alpha_y), np.degrees(result.alpha_z)
    design = np.full((len(ay), len(az), 3), np.nan)
    achieved = np.full_like(design, np.nan)
    index = {(round(float(a), 9), round(float(b), 9)): (i, j) for i, a in enumerate(result.alpha_y)
             for j, b in enumerate(result.alpha_z)}
    unreachable = []
    for p in result.points:
        i, j = index[(round(p.alpha_y, 9), round(p.alpha_z, 9))]
        design[i, j] = p.B_design * 1e3
        achieved[i, j] = p.B_achieved * 1e3
        if not p.reachable:
            unreachable.append((np.degrees(p.alpha_z), np.degrees(p.alpha_y)))
    lim = np.nanmax(np.abs(design))
    fig, axes = _subplots(2, 4, figsize=(16, 7), constrained_layout=True)
    # pixel centres on the grid values
    hz = (az[1] - az[0]) / 2 if len(az) > 1 else 0.5
    hy = (ay[1] - ay[0]) / 2 if len(ay) > 1 else 0.5
    extent = (az[0] - hz, az[-1] + hz, ay[-1] + hy, ay[0] - hy)
    for row, (data, label) in enumerate(((design, "designed"), (achieved, "achieved"))):
        for c, comp in enumerate("xyz"):
            ax = axes[row, c]
            im = ax.imshow(data[:, :, c], cmap="RdBu_r", vmin=-lim, vmax=lim, extent=extent, aspect="auto")
            if unreachable:
                ux, uy = zip(*unreachable)
                ax.plot(ux, uy, "x", color="red", ms=8, mew=2, label="unreachable")
            ax.set_title(f"{label} B{comp} (mT)")
            ax.set_xlabel("alpha_z (deg)")
            ax.set_ylabel("alpha_y (deg)")
            fig.colorbar(im, ax=ax, shrink=0.8)
    errors = np.degrees([p.angle_error_rad for p in result.points if p.reachable])
    ax = axes[0, 3]
    ax.hist(errors, bins=20, color="0.3")
    ax.set_xlabel("angular error (deg)")
    ax.set_ylabel("poses")
    s = result.summary()
    ax.set_title(f"mean {s['angle_error_deg']['mean']:.2f} deg (paper: 2.9 deg)")
    ax = axes[1, 3]
    amp = np.array([p.amplitude_error_T for p in result.points if p.reachable]) * 1e3
    ax.hist(amp, bins=20, color="0.5")
    ax.set_xlabel("amplitude error (mT)")
    ax.set_title(f"{s['n_reachable']}/{s['n_targets']} reachable")
    fig.suptitle("octant scan" + (" (with the error model)" if result.perturbed else " (perfect twin)"))
    return save_figure(fig, path)


def ramp_figure(twin, steps, path: Path) -> Path:
    """Three panels (seed paper Fig. 2C): |B| vs r with the lattice samples, designed vs achieved |B|, error."""
    from twin.field.targets import on_axis_field

    r_lat = np.array([s.lattice_distance_m for s in steps])
    target = np.array([s.target_T for s in steps]) * 1e3
    dist_only = np.array([s.distance_only_T for s in steps]) * 1e3
    tilt = np.array([s.tilt_assisted_T for s in steps]) * 1e3
    r = np.linspace(r_lat.min() * 0.9, r_lat.max() * 1.05, 400)
    fig, axes = _subplots(3, 1, figsize=(7, 10), constrained_layout=True)
    ax = axes[0]
    ax.plot(r * 1e3, on_axis_field(twin.field, r) * 1e3, "k-", lw=1, label="exact on-axis |B|(r)")
    for x in r_lat:
        ax.axvline(x * 1e3, color="tab:blue", lw=0.5, alpha=0.6)
    ax.plot(r_lat * 1e3, dist_only, "o", color="tab:blue", ms=3, label="samples on the 0.5 mm lattice")
    ax.set_xlabel("magnet centre to sensor (mm)")
    ax.set_ylabel("|B| (mT)")
    ax.legend()
    ax = axes[1]
    ax.plot(target, target, "k--", lw=1, label="designed")
    ax.plot(target, dist_only, "o", ms=4, label="distance only")
    ax.plot(target, tilt, "x", ms=5, label="tilt-assisted")
    ax.set_xlabel("designed |B| (mT)")
    ax.set_ylabel("achieved |B| (mT)")
    ax.legend()
    ax = axes[2]
    ax.plot(target, np.abs(dist_only - target), "o-", ms=4, label="distance only")
    ax.plot(target, np.abs(tilt - target), "x-", ms=5, label="tilt-assisted")
    ax.axhline(0.1, color="red", lw=0.8, ls=":", label="0.1 mT (paper's goal)")
    ax.set_yscale("log")
    ax.set_xlabel("designed |B| (mT)")
    ax.set_ylabel("|error| (mT)")
    ax.legend()
    return save_figure(fig, path)


def workspace_figure(volume, dex_slice, sensor_pos, path: Path) -> Path:
    """Top and side views of the reachable TCP volume (fraction of voxel columns reached) and the dexterity
    slice with the sensor marked."""
    reached = volume.counts > 0
    v, o = volume.voxel_m, volume.origin
    fig, axes = _subplots(1, 3, figsize=(16, 5), constrained_layout=True)
    top = reached.mean(axis=2).T
    ext = (o[0], o[0] + v * reached.shape[0], o[1], o[1] + v * reached.shape[1])
    im = axes[0].imshow(top, origin="lower", extent=ext, cmap="viridis")
    axes[0].set_title(f"reachable TCP volume {volume.volume_m3:.3f} m^3: top view\n(fraction of z voxels reached)")
    axes[0].set_xlabel("x (m)"), axes[0].set_ylabel("y (m)")
    fig.colorbar(im, ax=axes[0], shrink=0.8)
    side = reached.mean(axis=1).T
    ext = (o[0], o[0] + v * reached.shape[0], o[2], o[2] + v * reached.shape[2])
    im = axes[1].imshow(side, origin="lower", extent=ext, cmap="viridis")
    axes[1].set_title("side view (fraction of y voxels reached)")
    axes[1].set_xlabel("x (m)"), axes[1].set_ylabel("z (m)")
    fig.colorbar(im, ax=axes[1], shrink=0.8)
    s = dex_slice
    h = (s.x[1] - s.x[0]) / 2 if len(s.x) > 1 else 0.05
    im = axes[2].imshow(s.dexterity.T, origin="lower", extent=(s.x[0] - h, s.x[-1] + h, s.y[0] - h, s.y[-1] + h),
                        cmap="magma", vmin=0, vmax=1)
    axes[2].plot(sensor_pos[0], sensor_pos[1], "c*", ms=12, label="sensor")
    axes[2].set_title(f"dexterity at z = {s.z_m * 1e3:.0f} mm\n(fraction of field directions achieved)")
    axes[2].set_xlabel("x (m)"), axes[2].set_ylabel("y (m)")
    axes[2].legend(loc="upper right")
    fig.colorbar(im, ax=axes[2], shrink=0.8)
    return save_figure(fig, path)


def collision_figure(result, summary: dict, title: str, path: Path) -> Path:
    """Fig. 3A: each (alpha_y, alpha_z) target free (blue), colliding (red) or unreachable (grey)."""
    from matplotlib.colors import ListedColormap

    from twin.studies.scan import COLLIDING

    ay, az = np.degrees(result.alpha_y), np.degrees(result.alpha_z)
    status = np.full((len(ay), len(az)), np.nan)
    index = {(round(float(a), 9), round(float(b), 9)): (i, j) for i, a in enumerate(result.alpha_y)
             for j, b in enumerate(result.alpha_z)}
    for p in result.points:
        i, j = index[(round(p.alpha_y, 9), round(p.alpha_z, 9))]
        status[i, j] = 0 if p.reachable else (1 if p.reason in COLLIDING else 2)
    hz = (az[1] - az[0]) / 2 if len(az) > 1 else 0.5
    hy = (ay[1] - ay[0]) / 2 if len(ay) > 1 else 0.5
    fig, ax = _subplots(figsize=(7 + 0.05 * len(az), 5.5), constrained_layout=True)
    cmap = ListedColormap(["tab:blue", "tab:red", "0.75"])
    ax.imshow(status, cmap=cmap, vmin=-0.5, vmax=2.5, extent=(az[0] - hz, az[-1] + hz, ay[-1] + hy, ay[0] - hy),
              aspect="auto")
    ax.set_xlabel("alpha_z (deg)")
    ax.set_ylabel("alpha_y (deg)")
    handles = [Rectangle((0, 0), 1, 1, color=c) for c in ("tab:blue", "tab:red", "0.75")]
    ax.legend(handles, [f"free {summary['n_free']}", f"colliding {summary['n_colliding']}",
                        f"unreachable {summary['n_unreachable']}"], loc="upper left", bbox_to_anchor=(1.01, 1))
    hits = ", ".join(f"{k} {v}" for k, v in list(summary["colliding_with"].items())[:4])
    ax.set_title(f"{title}\ncolliding with: {hits or 'nothing'}", fontsize=10)
    return save_figure(fig, path)


def design_figure(result, path: Path, title: str = "") -> Path:
    """Next to each other: the plain axis-aligned collision map and the designed coverage (method per target)."""
    from matplotlib.colors import ListedColormap

    ay, az = np.degrees(result.alpha_y), np.degrees(result.alpha_z)
    index = {(round(float(a), 9), round(float(b), 9)): (i, j) for i, a in enumerate(result.alpha_y)
             for j, b in enumerate(result.alpha_z)}
    names = [*ORDER, "none"]
    axis_map = np.full((len(ay), len(az)), np.nan)
    design_map = np.full_like(axis_map, np.nan)
    for p in result.points:
        i, j = index[(round(p.alpha_y, 9), round(p.alpha_z, 9))]
        if "axis" in p.designs:
            axis_map[i, j] = 0 if p.covered(p.designs["axis"]) else 3
        d = p.chosen
        design_map[i, j] = names.index(d.method.removeprefix("auto:")) if p.covered(d) else 3
    hz = (az[1] - az[0]) / 2 if len(az) > 1 else 0.5
    hy = (ay[1] - ay[0]) / 2 if len(ay) > 1 else 0.5
    extent = (az[0] - hz, az[-1] + hz, ay[-1] + hy, ay[0] - hy)
    cmap = ListedColormap(["tab:blue", "tab:green", "tab:orange", "tab:red"])
    fig, axes = _subplots(1, 2, figsize=(13, 5.5), constrained_layout=True)
    s = result.summary()
    for ax, data, label in ((axes[0], axis_map, "axis-aligned poses (paper Fig. 3A)"),
                            (axes[1], design_map, f"designed: auto coverage {100 * s['coverage']['auto']:.0f} %")):
        ax.imshow(data, cmap=cmap, vmin=-0.5, vmax=3.5, extent=extent, aspect="auto")
        ax.set_xlabel("alpha_z (deg)")
        ax.set_ylabel("alpha_y (deg)")
        ax.set_title(label)
    handles = [Rectangle((0, 0), 1, 1, color=c) for c in ("tab:blue", "tab:green", "tab:orange", "tab:red")]
    axes[1].legend(handles, [*ORDER, "not covered"], loc="upper left", bbox_to_anchor=(1.01, 1))
    fig.suptitle(f"{title}: S >= 0.95 and <= 1 deg")
    return save_figure(fig, path)


def rehearsal_figures(summary: dict, out: Path) -> list[Path]:
    """Calibration (fitted vs true offsets) and NV (error and sigma per run) figures for the report."""
    out = Path(out)
    c = summary["calibration"]
    fig, axes = _subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    names = ["rot x", "rot y (alpha_y)", "rot z (alpha_z)"]
    axes[0].bar(np.arange(3) - 0.2, c["rotation_offset_deg"], 0.4, yerr=np.array(c["rotation_sigma_deg"]) * 3,
                label="fitted (3 sigma)")
    axes[0].bar(np.arange(3) + 0.2, c["rotation_true_deg"], 0.4, label="true")
    axes[0].set_xticks(range(3), names)
    axes[0].set_ylabel("sensor rotation offset (deg)")
    axes[0].legend()
    bars = axes[1].bar(["before", "after"], [c["residual_rms_before_mT"], c["residual_rms_after_mT"]],
                       color=["0.6", "tab:green"])
    axes[1].bar_label(bars, fmt="%.3f mT")
    axes[1].set_ylabel("Hall residual RMS (mT)")
    axes[1].set_yscale("log")
    paths = [save_figure(fig, out / "calibration.png")]
    nv = summary["nv"]
    runs = [k for k in ("trajectory_1", "trajectory_2", "adaptive") if nv[k].get("error_deg") is not None]
    fig, ax = _subplots(figsize=(6, 4), constrained_layout=True)
    for offset, key, label in ((-0.2, "error_deg", "error vs truth"), (0.2, "sigma_deg", "reported 1 sigma")):
        _capped_bars(ax, np.arange(len(runs)) + offset, [nv[k][key] for k in runs], label)
    ax.set_xticks(range(len(runs)), [r.replace("_", " ") for r in runs])
    ax.set_ylabel("deg")
    ax.set_ylim(0, NV_CAP_DEG * 1.25)
    ax.axhline(1.0, color="red", ls=":", label="1 deg")
    ax.set_title(f"bars above {NV_CAP_DEG:g} deg drawn at {NV_CAP_DEG:g} (hatched), their value written", fontsize=8)
    ax.legend(fontsize=8)
    paths.append(save_figure(fig, out / "nv.png"))
    return paths


NV_CAP_DEG = 5.0  # an ambiguous fit's sigma (132.9 deg seen) would flatten every other bar: drawn capped


def _capped_bars(ax, x, values, label) -> None:
    """Bars of ``values`` (deg) with those above NV_CAP_DEG drawn at the cap, hatched, and every value written."""
    values = np.asarray(values, float)
    bars = ax.bar(x, np.minimum(values, NV_CAP_DEG), 0.4, label=label)
    for bar, v in zip(bars, values):
        if v > NV_CAP_DEG:
            bar.set_hatch("//")
    ax.bar_label(bars, labels=[f"{v:.2g}" + (" (capped)" if v > NV_CAP_DEG else "") for v in values], fontsize=8)


def placement_heatmap(result, path: Path, title: str = "") -> Path:
    """``magtwin place``: the screened coverage at each base position (best over magnets and yaws), refused
    positions grey, the refinement's setups as dots; the best base, the given base and the sensor marked."""
    best_at: dict = {}
    for s in result.evaluated:
        if s.stage == "screen":
            key = s.base_xy_mm
            best_at[key] = max(best_at.get(key, -1.0), -1.0 if s.refused else s.coverage)
    fig, ax = _subplots(figsize=(7.5, 7), constrained_layout=True)
    ax.set_facecolor("0.93")
    pts = np.array(list(best_at), float).reshape(-1, 2)
    cov = np.array(list(best_at.values()), float)
    free = cov >= 0
    art = ax.scatter(pts[free, 0], pts[free, 1], c=100 * cov[free], cmap="viridis", vmin=0, vmax=100, marker="s",
                     s=220, edgecolors="none")
    ax.scatter(pts[~free, 0], pts[~free, 1], c="0.75", marker="x", s=40, label="base overlaps the scene")
    refined = np.array([s.base_xy_mm for s in result.evaluated if s.stage == "refine" and not s.refused],
                       float).reshape(-1, 2)
    ax.scatter(refined[:, 0], refined[:, 1], c="k", s=6, label="refinement")
    b, g = result.best.base_xy_mm, result.default.base_xy_mm
    ax.scatter([b[0]], [b[1]], marker="*", s=320, c="tab:red", edgecolors="k", label="best")
    ax.scatter([g[0]], [g[1]], marker="D", s=80, facecolors="none", edgecolors="tab:red", label="as given")
    ax.scatter([1e3 * result.sensor_xy_m[0]], [1e3 * result.sensor_xy_m[1]], marker="+", s=160, c="gold",
               label="sensor")
    fig.colorbar(art, ax=ax, label="coverage, screening grid (%)", shrink=0.7)
    ax.set_xlabel("base x (mm, world)")
    ax.set_ylabel("base y (mm, world)")
    ax.set_aspect("equal")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, fontsize=8)
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)


def sweep_figure(roll, arm, path: Path) -> Path:
    """``magtwin sweep``: the achieved field's direction error and magnitude per step, the roll sweep (joint 6)
    beside the whole-arm sweep, with each sweep's arm time."""
    fig, axes = _subplots(2, 1, figsize=(8, 6.5), sharex=True, constrained_layout=True)
    for (sweep, _, _, arm_s), colour in ((roll, "tab:blue"), (arm, "tab:orange")):
        ok = [s for s in sweep.steps if s.ok]
        x = [np.degrees(s.angle_rad) for s in ok]
        label = f"{sweep.method} ({arm_s:.1f} s of arm motion)"
        axes[0].plot(x, [np.degrees(s.angle_error_rad) for s in ok], "o-", ms=3, color=colour, label=label)
        axes[1].plot(x, [np.linalg.norm(s.B_achieved) * 1e3 for s in ok], "o-", ms=3, color=colour, label=label)
        missed = [np.degrees(s.angle_rad) for s in sweep.steps if not s.ok]
        axes[0].plot(missed, [0.0] * len(missed), "x", color=colour)
    axes[0].set_ylabel("direction error (deg)")
    axes[1].set_ylabel("|B| (mT)")
    axes[1].set_xlabel("field angle in the plane (deg)")
    axes[0].legend(fontsize=8)
    axes[0].set_title("field sweep in a plane at the sensor: wrist roll vs whole-arm motion")
    return save_figure(fig, path)
