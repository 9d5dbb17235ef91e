"""NV orientation from ODMR lines measured at known field vectors (seed paper Methods, Fig. 4F-G; docs/nv.md
section 4).

Unknowns: the NV axis n(alpha_y, alpha_z) (same convention as the targeting n), and a field scale.
Two methods:

* ``lines`` (default, exact): residuals are both measured lines against the eigenvalues of H for the field
  vectors B_k (known direction and magnitude, times a free scale k that absorbs a Hall/ODMR gain error).
* ``paper``: as the seed paper, the splitting nu2 - nu1 of each point is normalised by the measured |B|,
  nu_n = (nu2 - nu1) / |B_k| * max |B|, and fitted with a single free magnitude B.

The angle between the field and the axis is exact (cos theta = |n.B^|) unless ``angle="paper"``, the seed's
gamma = arccos |cos(dAz) cos(dAy)|, offered for comparison only. Standard errors from the Jacobian and the
residual variance. The sign of n is not observable: the reported representative has alpha_y in [0, 90] deg
(n_z <= 0, pointing into the table), alpha_z in (-180, 180].
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from calibration.errors import DataError
from calibration.nv.spin import D_HZ, GAMMA_HZ_PER_T, transition_frequencies
from twin.field.targets import angles, direction


@dataclass(frozen=True)
class NVFit:
    """An NV axis fitted from ODMR lines at known fields (``fit_nv_axis``).

    Attributes
    ----------
    alpha_y, alpha_z : float
        The axis n(alpha_y, alpha_z) (rad), alpha_y in [0, pi/2] (the sign of n is not observable).
    sigma_alpha_y, sigma_alpha_z : float
        Their standard errors (rad).
    B_T : float
        The fitted |B| (paper method) or the scale times the largest |B| (T).
    scale : float
        The field's fitted scale.
    polar_angles : ndarray
        Per point, the angle between the field and the axis (rad).
    residuals_Hz : ndarray
        Of the lines.
    method, angle : str
        How it was fitted.
    ambiguous : bool
        Another, distant axis fits as well (the sigmas are widened to cover it).
    alternatives : tuple
        The other acceptable minima, as (alpha_y, alpha_z).
    """
    alpha_y: float
    alpha_z: float
    sigma_alpha_y: float
    sigma_alpha_z: float
    B_T: float  # paper method: the free magnitude; lines method: the scale times max |B|
    scale: float
    polar_angles: np.ndarray  # per point, rad, between B_k and the fitted axis
    residuals_Hz: np.ndarray
    method: str
    angle: str
    ambiguous: bool = False  # another, distant axis fits as well: sigmas widened to cover it
    alternatives: tuple = ()  # (alpha_y, alpha_z) of the other acceptable minima

    @property
    def axis(self) -> np.ndarray:
        return direction(self.alpha_y, self.alpha_z)

    @property
    def sigma_cone(self) -> float:
        """1-sigma angular uncertainty of the axis (rad): alpha_z counts with cos(alpha_y)."""
        return float(np.hypot(self.sigma_alpha_y, self.sigma_alpha_z * np.cos(self.alpha_y)))


def canonical(alpha_y, alpha_z) -> tuple[float, float]:
    """Representative of +-n with alpha_y in [0, 90] deg."""
    n = direction(alpha_y, alpha_z)
    if n[2] > 0:
        n = -n
    ay, az = angles(n)
    return float(ay), float(az)


def _theta(alpha_y, alpha_z, B_dir, angle):
    if angle == "paper":
        bay, baz = angles(B_dir)
        return np.arccos(np.clip(np.abs(np.cos(baz - alpha_z) * np.cos(bay - alpha_y)), 0, 1))
    return np.arccos(np.clip(np.abs(B_dir @ direction(alpha_y, alpha_z)), 0, 1))


def _lines_at(theta, B, D, Pi, gamma):
    B_nv = np.stack([B * np.sin(theta), np.zeros_like(theta), B * np.cos(theta)], axis=-1)
    return transition_frequencies(B_nv, D, Pi, gamma)


def validate_points(B_lab_T, nu_Hz) -> tuple[np.ndarray, np.ndarray]:
    B = np.asarray(B_lab_T, float)
    nu = np.asarray(nu_Hz, float)
    if B.ndim != 2 or B.shape[1] != 3 or nu.shape != (len(B), 2):
        raise DataError(f"need one field vector (3) and two lines per point, got {B.shape} and {nu.shape}")
    if not (np.all(np.isfinite(B)) and np.all(np.isfinite(nu))):
        raise DataError("field or lines contain NaN or infinite values")
    if len(B) < 3:
        raise DataError(f"{len(B)} points cannot fix an NV axis and a field scale (3 parameters): give at least 3")
    mags = np.linalg.norm(B, axis=1)
    if np.any(mags == 0):
        raise DataError("a field vector is zero")
    return B, nu


def fit_nv_axis(B_lab_T, nu_Hz, *, D=D_HZ, Pi=0.0, gamma=GAMMA_HZ_PER_T, method="lines", angle="exact",
                n_starts: int = 24) -> NVFit:
    """The NV axis from ODMR lines measured at known fields (``docs/nv.md`` section 4).

    Parameters
    ----------
    B_lab_T : array_like, shape (N, 3)
        The fields, lab (sensor) frame (T); at least 3 non-coplanar.
    nu_Hz : array_like, shape (N, 2)
        The two lines at each (Hz).
    D, Pi, gamma : float
        Zero-field splitting (Hz), strain (Hz), gyromagnetic ratio (Hz/T).
    method : {"lines", "paper"}
        Both lines against the exact eigenvalues, or the paper's |B|-normalised splitting.
    angle : {"exact", "paper"}
        The angle between field and axis: exact, or the paper's approximation.
    n_starts : int
        Starting axes of the multi-start fit.

    Returns
    -------
    NVFit
        The axis, its sigmas, and whether the data decide it.
    """
    B, nu = validate_points(B_lab_T, nu_Hz)
    mags = np.linalg.norm(B, axis=1)
    B_dir = B / mags[:, None]
    residuals, x_scale = _residuals(method, B_dir, mags, nu, D, Pi, gamma, angle)
    fits = []
    for n0 in _start_axes(n_starts):
        ay0, az0 = angles(n0)
        fits.append(least_squares(residuals, x_scale(float(ay0), float(az0)), method="lm", xtol=1e-12, ftol=1e-12))
    best = min(fits, key=lambda f: f.cost)
    p = best.x
    dof = max(1, best.fun.size - 3)
    # Residual variance, floored at the typical fitted-line noise so a near-exact fit cannot claim zero error.
    s2 = max(2 * best.cost / dof, (0.05) ** 2)
    cov = np.linalg.pinv(best.jac.T @ best.jac) * s2
    sig = np.sqrt(np.clip(np.diag(cov), 0, None))
    ay, az = canonical(p[0], p[1])
    alternatives = _alternatives(fits, best, s2, ay, az, sig)
    if alternatives:
        spread_y = max(abs(a2 - ay) for a2, _ in alternatives)
        spread_z = max(abs((z2 - az + np.pi) % (2 * np.pi) - np.pi) for _, z2 in alternatives)
        sig = sig.copy()
        sig[0], sig[1] = max(sig[0], spread_y), max(sig[1], spread_z)
    scale = float(p[2]) if method == "lines" else float(p[2] / mags.max())
    theta = _theta(ay, az, B_dir, "exact")
    return NVFit(ay, az, float(sig[0]), float(sig[1]), float(scale * mags.max()), scale, theta,
                 best.fun * 1e6, method, angle, bool(alternatives), tuple(alternatives))


def _residuals(method, B_dir, mags, nu, D, Pi, gamma, angle):
    """The residual function (MHz) of (alpha_y, alpha_z, third) and its starting point from two angles: the
    third parameter is the field scale for "lines", the largest |B| for "paper"."""
    if method == "paper":
        split = (nu[:, 1] - nu[:, 0]) / mags * mags.max()

        def residuals(p):
            ay, az, b = p
            lines = _lines_at(_theta(ay, az, B_dir, angle), np.full(len(B_dir), b), D, Pi, gamma)
            return (lines[:, 1] - lines[:, 0] - split) / 1e6
        return residuals, lambda ay, az: [ay, az, mags.max()]
    if method == "lines":
        def residuals(p):
            ay, az, k = p
            lines = _lines_at(_theta(ay, az, B_dir, angle), k * mags, D, Pi, gamma)
            return ((lines - nu) / 1e6).ravel()
        return residuals, lambda ay, az: [ay, az, 1.0]
    raise DataError(f"method must be 'lines' or 'paper', got {method!r}")


def _alternatives(fits, best, s2: float, ay: float, az: float, sig: np.ndarray) -> list[tuple[float, float]]:
    """Other minima that fit about as well and point elsewhere: the data cannot decide. "About as well" is a
    delta chi^2 < 6 (95 % for two angles) or a residual sum within 3x the best: the field vectors carry Hall
    noise too, which the line residuals alone understate (a wrong axis can fit noisy fields better)."""
    alternatives = []
    for f in fits:
        if 2 * (f.cost - best.cost) / s2 < 6 or f.cost <= 3 * best.cost:
            a2, z2 = canonical(f.x[0], f.x[1])
            if angular_error(direction(a2, z2), direction(ay, az)) > 3 * np.hypot(sig[0], sig[1]):
                if all(angular_error(direction(a2, z2), direction(*alt)) > np.radians(1) for alt in alternatives):
                    alternatives.append((a2, z2))
    return alternatives


def _start_axes(n: int) -> np.ndarray:
    from twin.core.rotations import fibonacci_sphere

    d = fibonacci_sphere(2 * n)
    return d[d[:, 2] <= 0]  # one representative of each +-n pair


def angular_error(axis_a, axis_b) -> float:
    """Angle (rad) between two NV axes, sign ignored."""
    a = np.asarray(axis_a) / np.linalg.norm(axis_a)
    b = np.asarray(axis_b) / np.linalg.norm(axis_b)
    return float(np.arccos(np.clip(abs(a @ b), 0, 1)))


def read_nv_points(path, D=D_HZ, Pi=0.0, gamma=GAMMA_HZ_PER_T) -> tuple[np.ndarray, np.ndarray]:
    """(B (N,3) in T, lines (N,2) in Hz, each row's lines in ascending order: which column holds the lower
    one carries no meaning) from a CSV with bx_mT, by_mT, bz_mT, nu1_MHz, nu2_MHz; DataError when the columns
    look like the wrong units."""
    from calibration.nv.odmr import read_csv_columns
    from calibration.nv.spin import field_magnitude

    cols = read_csv_columns(path, ["bx_mT", "by_mT", "bz_mT", "nu1_MHz", "nu2_MHz"])
    B = np.column_stack([cols["bx_mT"], cols["by_mT"], cols["bz_mT"]]) * 1e-3
    nu = np.sort(np.column_stack([cols["nu1_MHz"], cols["nu2_MHz"]]) * 1e6, axis=1)
    if np.median(nu) < 1e8:
        raise DataError(f"{path}: nu1_MHz / nu2_MHz look like GHz (median {np.median(nu) / 1e6:.4g}): give MHz")
    if np.any(nu <= 0):
        bad = int(np.flatnonzero((nu <= 0).any(1))[0])
        raise DataError(f"{path}: row {bad + 2}: nu1_MHz and nu2_MHz must be positive")
    from_lines = field_magnitude(nu[:, 0], nu[:, 1], D, Pi, gamma)
    given = np.linalg.norm(B, axis=1)
    if np.median(given) > 0 and np.median(from_lines / np.maximum(given, 1e-30)) > 100:
        raise DataError(f"{path}: the field columns look like tesla (median |B| {np.median(given) * 1e3:.3g} "
                        f"'mT', the lines say {np.median(from_lines) * 1e3:.3g} mT): bx_mT, by_mT, bz_mT must be in mT")
    return B, nu
