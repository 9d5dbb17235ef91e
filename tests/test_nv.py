"""NV model: eigendecomposition against the closed forms, zero field, ODMR simulation and fit."""
import numpy as np
import pytest

from calibration.nv.odmr import fit_resonances
from calibration.nv.spin import (
    PAPER_D_HZ,
    PAPER_PI_HZ,
    contrast,
    field_magnitude,
    hamiltonian,
    parallel_perpendicular,
    polar_angle,
    simulate_spectrum,
    transition_frequencies,
)


def random_fields(rng, n, lo=5e-3, hi=80e-3):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * rng.uniform(lo, hi, (n, 1))


def test_hamiltonian_is_hermitian_with_the_characteristic_polynomial(rng):
    """det(l - H) = l^3 - 2D l^2 + (D^2 - E^2 - b^2) l + b^2 sin^2 theta (D - E cos 2 phi) (docs/nv.md section 2)."""
    D, E, g = 2.87e9, 4e6, 28.03e9
    B = random_fields(rng, 50)
    H = hamiltonian(B, D, E, g)
    np.testing.assert_allclose(H, np.conj(np.swapaxes(H, -1, -2)))
    lam = np.linalg.eigvalsh(H)
    b = g * np.linalg.norm(B, axis=1)
    theta = np.arccos(B[:, 2] / np.linalg.norm(B, axis=1))
    phi = np.arctan2(B[:, 1], B[:, 0])
    for k in range(3):
        x = lam[:, k]
        poly = x**3 - 2 * D * x**2 + (D**2 - E**2 - b**2) * x + b**2 * np.sin(theta) ** 2 * (D - E * np.cos(2 * phi))
        assert np.max(np.abs(poly) / D**3) < 1e-12


def test_closed_forms_round_trip(rng):
    B = random_fields(rng, 2000)
    nu = transition_frequencies(B)
    mag = np.linalg.norm(B, axis=1)
    np.testing.assert_allclose(field_magnitude(nu[:, 0], nu[:, 1]), mag, rtol=1e-9)
    theta = np.arccos(np.abs(B[:, 2]) / mag)
    np.testing.assert_allclose(polar_angle(nu[:, 0], nu[:, 1]), theta, rtol=1e-9, atol=1e-9)
    par, perp = parallel_perpendicular(nu[:, 0], nu[:, 1])
    np.testing.assert_allclose(par, np.abs(B[:, 2]), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(perp, np.hypot(B[:, 0], B[:, 1]), rtol=1e-9, atol=1e-12)
    # |B| is exact with strain too
    nu_e = transition_frequencies(B, Pi=PAPER_PI_HZ)
    np.testing.assert_allclose(field_magnitude(nu_e[:, 0], nu_e[:, 1], Pi=PAPER_PI_HZ), mag, rtol=1e-9)


def test_zero_field_lines_are_2_pi_apart():
    nu = transition_frequencies(np.zeros(3), PAPER_D_HZ, PAPER_PI_HZ)
    assert nu[1] - nu[0] == pytest.approx(3.7030e6, abs=1)
    assert np.mean(nu) == pytest.approx(PAPER_D_HZ, abs=1)


def test_worked_example():
    nu = transition_frequencies(5e-3 * np.array([np.sin(np.pi / 6), 0, np.cos(np.pi / 6)]))
    np.testing.assert_allclose(nu / 1e9, [2.75123, 2.99391], atol=5e-6)


def test_contrast_falls_with_transverse_field():
    c = contrast(np.array([0, 5e-3, 10e-3, 13e-3, 30e-3]), 0.3)
    assert c[0] == 0.3 and np.all(np.diff(c) < 0)
    assert c[3] == pytest.approx(0.15)


def test_simulated_spectrum_fits_back_to_its_lines():
    B = np.array([2e-3, 1e-3, 4e-3])
    f = np.arange(2.7e9, 3.05e9, 0.5e6)
    y = simulate_spectrum(B, f, counts=5e4, rng=np.random.default_rng(3))
    assert np.array_equal(y, simulate_spectrum(B, f, counts=5e4, rng=np.random.default_rng(3)))  # seeded
    fit = fit_resonances(f, y)
    truth = transition_frequencies(B)
    assert np.all(np.abs(fit.nu_Hz - truth) < 4 * fit.sigma_Hz + 1e3)
    assert np.all(fit.sigma_Hz > 0) and np.all(fit.sigma_Hz < 0.5e6)


def test_fit_refuses_bad_spectra():
    from calibration.errors import DataError

    with pytest.raises(DataError, match="at least 10"):
        fit_resonances([1, 2, 3], [1, 1, 1])
    with pytest.raises(DataError, match="NaN"):
        fit_resonances(np.arange(20.0), np.r_[np.ones(19), np.nan])
