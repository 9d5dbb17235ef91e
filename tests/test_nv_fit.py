"""NV orientation fit on data whose truth is known."""
import numpy as np
import pytest

from calibration.errors import DataError
from calibration.nv.axis import angular_error, fit_nv_axis
from calibration.nv.spin import PAPER_PI_HZ, lines_for_lab_fields
from twin.field.targets import direction


def trajectory_fields(mags=np.linspace(4e-3, 7e-3, 6)):
    """The paper's trajectory 1 shape: alpha_y = 20 deg, alpha_z in 5 deg steps, six poses, |B| rising."""
    return direction(np.radians(20), np.radians(10 + 5 * np.arange(6))) * mags[:, None]


@pytest.mark.slow  # a subprocess or a long simulation: not in the quick loop
def test_random_orientations_six_poses_noise_0p2_MHz():
    rng = np.random.default_rng(11)
    errors, inside = [], []
    for _ in range(40):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        B = trajectory_fields()
        nu = lines_for_lab_fields(B, n) + rng.normal(0, 0.2e6, (6, 2))
        fit = fit_nv_axis(B, nu)
        error = angular_error(fit.axis, n)
        errors.append(np.degrees(error))
        inside.append(error <= 3 * fit.sigma_cone)  # the truth within the 3-sigma cone of the reported axis
    assert np.median(errors) <= 1.0, np.median(errors)
    assert np.mean(inside) >= 0.95, np.mean(inside)


def test_representative_half_space_and_sign_invariance():
    n = np.array([0.3, -0.4, 0.866])
    n /= np.linalg.norm(n)
    B = trajectory_fields()
    a = fit_nv_axis(B, lines_for_lab_fields(B, n))
    b = fit_nv_axis(B, lines_for_lab_fields(B, -n))
    assert 0 <= a.alpha_y <= np.pi / 2 and a.axis[2] <= 0
    assert a.alpha_y == pytest.approx(b.alpha_y, abs=1e-6) and a.alpha_z == pytest.approx(b.alpha_z, abs=1e-6)
    assert angular_error(a.axis, n) < 1e-5
    np.testing.assert_allclose(np.cos(a.polar_angles), np.abs(B @ n) / np.linalg.norm(B, axis=1), atol=1e-6)


def test_free_field_scale_absorbs_a_hall_gain_error():
    n = direction(0.5, 1.0)
    B = trajectory_fields()
    fit = fit_nv_axis(B * 1.05, lines_for_lab_fields(B, n))  # Hall reads 5 % high
    assert fit.scale == pytest.approx(1 / 1.05, rel=1e-5)
    assert angular_error(fit.axis, n) < 1e-4


@pytest.mark.slow  # a subprocess or a long simulation: not in the quick loop
def test_paper_method_and_angle_are_approximations():
    rng = np.random.default_rng(2)
    exact, paper = [], []
    for _ in range(10):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        B = trajectory_fields()
        nu = lines_for_lab_fields(B, n)
        exact.append(angular_error(fit_nv_axis(B, nu).axis, n))
        paper.append(angular_error(fit_nv_axis(B, nu, method="paper", angle="paper").axis, n))
    assert np.median(exact) < 1e-4
    assert np.median(paper) > np.median(exact)


def test_strain_is_a_known_constant():
    n = direction(0.7, -0.4)
    B = trajectory_fields() * 2  # stronger than the strain
    fit = fit_nv_axis(B, lines_for_lab_fields(B, n, Pi=PAPER_PI_HZ), Pi=PAPER_PI_HZ)
    assert np.degrees(angular_error(fit.axis, n)) < 0.5


def test_bad_points():
    B = trajectory_fields()
    nu = lines_for_lab_fields(B, direction(0.2, 0.3))
    with pytest.raises(DataError, match="at least 3"):
        fit_nv_axis(B[:2], nu[:2])
    bad = nu.copy()
    bad[1, 0] = np.nan
    with pytest.raises(DataError, match="NaN"):
        fit_nv_axis(B, bad)
