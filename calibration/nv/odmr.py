"""Two-Lorentzian fit of an ODMR spectrum: the two lines with standard errors (docs/nv.md section 5)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import find_peaks

from calibration.errors import DataError
from twin.core.textfiles import read_csv_columns as _read_csv_columns


@dataclass(frozen=True)
class ResonanceFit:
    """The two ODMR lines fitted from a spectrum (``fit_resonances``).

    Attributes
    ----------
    nu_Hz, sigma_Hz : ndarray, shape (2,)
        The lines and their standard errors (Hz).
    fwhm_Hz, depth : ndarray, shape (2,)
        Their widths (Hz) and contrasts.
    baseline : float
        The normalised signal far from them.
    residual_rms : float
        Of the fit.
    """
    nu_Hz: np.ndarray  # (2,) nu1 < nu2
    sigma_Hz: np.ndarray  # (2,) standard errors
    fwhm_Hz: np.ndarray
    depth: np.ndarray
    baseline: float
    residual_rms: float


def _model(p, f):
    nu1, nu2, w1, w2, c1, c2, base = p
    return base * (1 - c1 * (w1 / 2) ** 2 / ((f - nu1) ** 2 + (w1 / 2) ** 2)
                   - c2 * (w2 / 2) ** 2 / ((f - nu2) ** 2 + (w2 / 2) ** 2))


def fit_resonances(freqs_Hz, signal) -> ResonanceFit:
    """Two Lorentzian dips fitted to an ODMR spectrum.

    Parameters
    ----------
    freqs_Hz : array_like, shape (M,)
        Microwave frequencies (Hz).
    signal : array_like, shape (M,)
        The normalised fluorescence.

    Returns
    -------
    ResonanceFit
        The lines with standard errors.
    """
    f = np.asarray(freqs_Hz, float)
    y = np.asarray(signal, float)
    if f.ndim != 1 or f.shape != y.shape or len(f) < 10:
        raise DataError(f"spectrum needs at least 10 points of frequency and signal, got {len(f)}")
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(y))):
        raise DataError("spectrum contains NaN or infinite values")
    order = np.argsort(f)
    f, y = f[order], y[order]
    if np.any(np.diff(f) <= 0):
        raise DataError("spectrum has repeated frequencies: one signal value per frequency")
    base = float(np.median(y))
    if not base > 0:
        raise DataError(f"spectrum baseline is {base:g}: give the normalised or raw signal (positive counts)")
    step = float(np.median(np.diff(f)))
    smooth = np.convolve(base - y, np.ones(5) / 5, mode="same")
    peaks, props = find_peaks(smooth, distance=max(1, int(3e6 / step)), prominence=0)
    if len(peaks) == 0:
        raise DataError("no dip found in the spectrum")
    best = peaks[np.argsort(props["prominences"])[::-1][:2]]
    if len(best) == 1:  # unresolved: start the two lines either side of the one dip
        best = np.array([best[0], best[0]])
    nu0 = np.sort(f[best]) + (np.array([-1e6, 1e6]) if best[0] == best[-1] else 0)
    depth0 = np.clip((base - np.interp(nu0, f, y)) / base, 1e-3, 1)
    p0 = [nu0[0], nu0[1], 6e6, 6e6, depth0[0], depth0[1], base]
    lo = [f[0], f[0], step, step, 0, 0, 0]
    hi = [f[-1], f[-1], (f[-1] - f[0]), (f[-1] - f[0]), 1, 1, 2 * base + 1]
    scale = np.array([1e6, 1e6, 1e6, 1e6, 0.01, 0.01, 0.01])
    fit = least_squares(lambda p: _model(p * scale, f) - y, np.array(p0) / scale,
                        bounds=(np.array(lo) / scale, np.array(hi) / scale))
    p = fit.x * scale
    dof = max(1, len(f) - len(p))
    s2 = np.sum(fit.fun**2) / dof
    cov_scaled = np.linalg.pinv(fit.jac.T @ fit.jac) * s2  # in the well-conditioned scaled parameters
    sig = np.sqrt(np.diag(cov_scaled)) * scale
    idx = np.argsort(p[:2])
    result = ResonanceFit(p[:2][idx], sig[:2][idx], p[2:4][idx], p[4:6][idx], float(p[6]), float(np.sqrt(s2)))
    _check_significant(result, sig[4:6][idx], f)
    return result


MIN_DEPTH_SIGMAS = 5.0


def _check_significant(fit: ResonanceFit, depth_sigma, f) -> None:
    """DataError when the fitted dips do not stand out of the noise: a fit of pure noise returns lines with
    small formal errors, which would be believed."""
    depth_abs = fit.depth * fit.baseline
    noise = fit.residual_rms
    weak = (fit.depth < MIN_DEPTH_SIGMAS * depth_sigma) | (depth_abs < 4 * noise) | ~np.isfinite(fit.sigma_Hz)
    too_wide = fit.fwhm_Hz > 0.5 * (f[-1] - f[0])
    if np.any(weak | too_wide):
        raise DataError(f"no resonance stands out of the noise (dip depths {np.round(depth_abs, 5).tolist()} against "
                        f"noise {noise:.2g} per point): this spectrum cannot give its lines")


def is_spectrum_csv(path: Path | str) -> bool:
    """Whether ``path`` is a spectrum CSV of ours (its header): the only kind of file a new one may replace."""
    with open(path, encoding="utf-8") as fh:
        return fh.readline().strip() == "freq_MHz,signal"


def read_spectrum(path: Path | str) -> tuple[np.ndarray, np.ndarray]:
    """CSV with columns freq_MHz, signal -> (Hz, signal)."""
    rows = read_csv_columns(path, ["freq_MHz", "signal"])
    return rows["freq_MHz"] * 1e6, rows["signal"]


def read_csv_columns(path: Path | str, required: list[str]) -> dict[str, np.ndarray]:
    """The named numeric columns of a CSV; DataError naming what is missing or not a finite number."""
    return _read_csv_columns(path, required, "CSV file", error=DataError)
