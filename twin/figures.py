"""PNG figures (matplotlib, Agg backend: no display needed)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from twin.scan import ScanResult  # noqa: E402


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
    fig, axes = plt.subplots(2, 4, figsize=(16, 7), constrained_layout=True)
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
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
