"""NV-centre ground-state spin model (frequency units, H/h), batched.

    H = D Sz^2 + Pi (Sx^2 - Sy^2) + gamma B.S          (NV frame: z = NV axis, x = strain axis)

Basis |+1>, |0>, |-1>. Levels by ``numpy.linalg.eigh`` on stacks of 3x3 matrices; lines nu1 = l1 - l0,
nu2 = l2 - l0 (l0 the ms=0-like level, lowest below the level anticrossing, |B| < ~100 mT).
Closed forms (docs/nv.md section 3, after Balasubramanian et al., Nature 455, 648 (2008)) invert the lines:
|B| exactly with Pi; the polar angle theta, B_par and B_perp for Pi = 0.
SI inside: B in T, frequencies in Hz.
"""
from __future__ import annotations

import numpy as np

GAMMA_HZ_PER_T = 28.03e9  # project default (docs/nv.md section 1)
D_HZ = 2.870e9
PAPER_D_HZ = 2.8704e9
PAPER_PI_HZ = 1.8515e6

_S = 1 / np.sqrt(2)
SX = np.array([[0, _S, 0], [_S, 0, _S], [0, _S, 0]], complex)
SY = np.array([[0, -1j * _S, 0], [1j * _S, 0, -1j * _S], [0, 1j * _S, 0]], complex)
SZ = np.diag([1.0, 0.0, -1.0]).astype(complex)


def hamiltonian(B_nv, D=D_HZ, Pi=0.0, gamma=GAMMA_HZ_PER_T) -> np.ndarray:
    """(..., 3, 3) Hamiltonians (Hz) for fields B_nv (..., 3) in the NV frame (T)."""
    B = np.asarray(B_nv, float)
    H0 = D * SZ @ SZ + Pi * (SX @ SX - SY @ SY)
    return H0 + gamma * (B[..., 0, None, None] * SX + B[..., 1, None, None] * SY + B[..., 2, None, None] * SZ)


def transition_frequencies(B_nv, D=D_HZ, Pi=0.0, gamma=GAMMA_HZ_PER_T) -> np.ndarray:
    """The two ODMR lines of an NV in a field given in its own frame (exact eigenvalues of the ground-state
    Hamiltonian, ``docs/nv.md`` section 1).

    Parameters
    ----------
    B_nv : array_like, shape (..., 3)
        Fields in the NV frame (z along the axis, x toward the strain), T.
    D, Pi, gamma : float
        Zero-field splitting (Hz), strain (Hz), gyromagnetic ratio (Hz/T).

    Returns
    -------
    ndarray, shape (..., 2)
        nu1 < nu2 (Hz).

    Examples
    --------
    >>> from calibration.nv.spin import transition_frequencies
    >>> (transition_frequencies([0.0, 0.0, 5e-3]) / 1e9).round(5)  # 5 mT along the axis: D -+ gamma B
    array([2.72985, 3.01015])
    """
    levels = np.linalg.eigvalsh(hamiltonian(B_nv, D, Pi, gamma))
    return levels[..., 1:] - levels[..., :1]


def nv_frame(axis, strain_azimuth=0.0) -> np.ndarray:
    """Rotation (3,3) whose columns are the NV frame's x (strain), y, z (= axis) in the lab frame."""
    z = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(strain_azimuth), np.sin(strain_azimuth)
    x, y = c * x + s * y, -s * x + c * y
    return np.column_stack([x, y, z])


def lines_for_lab_fields(B_lab, axis, D=D_HZ, Pi=0.0, gamma=GAMMA_HZ_PER_T, strain_azimuth=0.0) -> np.ndarray:
    """The two ODMR lines for fields given in the lab (sensor) frame on an NV with a given axis.

    Parameters
    ----------
    B_lab : array_like, shape (..., 3)
        Fields (T).
    axis : array_like, shape (3,)
        The NV axis.
    D, Pi, gamma : float
        The NV's constants (Hz, Hz, Hz/T).
    strain_azimuth : float
        The strain axis's azimuth about the NV axis (rad).

    Returns
    -------
    ndarray, shape (..., 2)
        nu1 < nu2 (Hz).
    """
    R = nv_frame(axis, strain_azimuth)
    return transition_frequencies(np.asarray(B_lab, float) @ R, D, Pi, gamma)


# --- closed-form inversions ---------------------------------------------------------------------------------

def field_magnitude(nu1, nu2, D=D_HZ, Pi=0.0, gamma=GAMMA_HZ_PER_T):
    """|B| (T) from the two lines, exact with Pi: (gamma B)^2 = (nu1^2 + nu2^2 - nu1 nu2 - D^2)/3 - Pi^2."""
    nu1, nu2 = np.asarray(nu1, float), np.asarray(nu2, float)
    b2 = (nu1**2 + nu2**2 - nu1 * nu2 - D**2) / 3 - Pi**2
    return np.sqrt(np.maximum(b2, 0)) / gamma


def polar_angle(nu1, nu2, D=D_HZ):
    """theta in [0, 90] deg (rad) between B and the NV axis, Pi = 0:
    D cos 2theta = [7D^3 + 2(nu1+nu2)(2(nu1^2+nu2^2) - 5 nu1 nu2) - 3D(nu1^2+nu2^2-nu1 nu2)] / [9(nu1^2+nu2^2-nu1 nu2-D^2)]."""
    nu1, nu2 = np.asarray(nu1, float), np.asarray(nu2, float)
    q = nu1**2 + nu2**2 - nu1 * nu2
    cos2 = (7 * D**3 + 2 * (nu1 + nu2) * (2 * (nu1**2 + nu2**2) - 5 * nu1 * nu2) - 3 * D * q) / (9 * (q - D**2) * D)
    theta = 0.5 * np.arccos(np.clip(cos2, -1, 1))
    return np.minimum(theta, np.pi - theta)


def parallel_perpendicular(nu1, nu2, D=D_HZ, gamma=GAMMA_HZ_PER_T):
    """(B_par, B_perp) in T, Pi = 0."""
    nu1, nu2 = np.asarray(nu1, float), np.asarray(nu2, float)
    par2 = -(D + nu1 - 2 * nu2) * (D + nu2 - 2 * nu1) * (D + nu1 + nu2) / (27 * D)
    perp2 = -(2 * D - nu1 - nu2) * (2 * D + 2 * nu1 - nu2) * (2 * D - nu1 + 2 * nu2) / (27 * D)
    return np.sqrt(np.maximum(par2, 0)) / gamma, np.sqrt(np.maximum(perp2, 0)) / gamma


# --- ODMR spectra -------------------------------------------------------------------------------------------

CONTRAST_BC_T = 13e-3  # fitted approximation of the NV's rate model (docs/nv.md section 5)


def contrast(B_perp_T, C0=0.25):
    """ODMR contrast against transverse field: C0 / (1 + (B_perp / 13 mT)^2.1)."""
    return C0 / (1 + (np.asarray(B_perp_T, float) / CONTRAST_BC_T) ** 2.1)


def lorentzian_dips(f, nu, fwhm, depth):
    """1 - sum_k depth_k L(f; nu_k, fwhm_k), peak-normalised Lorentzians."""
    f = np.asarray(f, float)[:, None]
    hw = np.asarray(fwhm, float) / 2
    return 1 - np.sum(np.asarray(depth) * hw**2 / ((f - np.asarray(nu)) ** 2 + hw**2), axis=1)


def simulate_spectrum(B_nv, freqs_Hz, *, D=D_HZ, Pi=0.0, gamma=GAMMA_HZ_PER_T, fwhm_Hz=6e6, C0=0.25,
                      counts=2e4, rng=None) -> np.ndarray:
    """A simulated ODMR spectrum: two Lorentzian dips at the lines, the contrast falling with the transverse field,
    shot noise on ``counts`` photons per frequency point.

    Parameters
    ----------
    B_nv : array_like, shape (3,)
        The field in the NV frame (T).
    freqs_Hz : array_like, shape (M,)
        Microwave frequencies (Hz).
    D, Pi, gamma : float
        The NV's constants (Hz, Hz, Hz/T).
    fwhm_Hz : float
        Line width (Hz).
    C0 : float
        Contrast at zero transverse field.
    counts : float
        Photons per frequency point.
    rng : numpy.random.Generator, optional
        The noise's generator.

    Returns
    -------
    ndarray, shape (M,)
        The normalised signal.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    B_nv = np.asarray(B_nv, float)
    nu = transition_frequencies(B_nv, D, Pi, gamma)
    c = float(contrast(np.hypot(B_nv[0], B_nv[1]), C0))
    clean = lorentzian_dips(freqs_Hz, nu, [fwhm_Hz, fwhm_Hz], [c, c])
    return rng.poisson(counts * clean) / counts
