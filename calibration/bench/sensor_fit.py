"""Calibration of the twin against Hall-sensor readings (seed paper Fig. 2A; docs/calibration.md).

Data: joint configurations q_i (the arm's own, exact up to repeatability) and Hall readings b_i (sensor frame).
Model, with the magnet poses from the twin's forward kinematics:

    b_i = K R^T [ s B_magnet(p; pose_i) ] + o,     R = exp([dtheta]) R_nominal,  p = p_nominal + dp

Parameters: sensor position offset dp (3), sensor rotation offset dtheta (3, a rotation vector about the
world axes: its y and z parts are the paper's alpha_y / alpha_z offsets), magnet polarization scale s, Hall
offset o (3, sensor frame). A constant background field is indistinguishable from the Hall offset (both are
constant in the sensor frame), so o carries both. Optionally a 3x3 gain/cross-axis matrix K (9 more); K
absorbs any rotation, so with K the rotation offset is fixed and reported as part of K.

Standard errors from the Jacobian and the residual variance; correlations and the condition number of the
scaled normal matrix flag what this trajectory cannot identify.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from calibration.errors import DataError
from twin.bench.hall_model import HallModel
from twin.core.lazy import lazy_module

optimize = lazy_module("scipy.optimize")
transform = lazy_module("scipy.spatial.transform")

NAMES = ["dx_m", "dy_m", "dz_m", "rot_x_rad", "rot_y_rad", "rot_z_rad", "polarization_scale",
         "offset_x_T", "offset_y_T", "offset_z_T"]
GAIN_NAMES = ["K00", "K01", "K02", "K11", "K12", "K22"]  # the gain's symmetric part (docs/calibration.md section 4)
_UPPER = np.triu_indices(3)


def gain_matrix(upper) -> np.ndarray:
    """The symmetric gain matrix I + S from S's upper triangle (6,): a chip's axis gains and cross-axis terms. Its
    rotational part is the sensor's rotation, which the fit keeps in the sensor pose, not in K (K R^T of any
    sensor is P U R^T = P (R U^T)^T with P symmetric: one polar decomposition, so the split is unique)."""
    S = np.zeros((3, 3))
    S[_UPPER] = upper
    return np.eye(3) + S + np.triu(S, 1).T
# Parameter scales for conditioning: 1 mm, 1 deg, 1 %, 0.1 mT, gain 1 %
SCALES = np.array([1e-3] * 3 + [math.radians(1)] * 3 + [0.01] + [1e-4] * 3)


@dataclass
class HallCalibration:
    """A fitted sensor-only calibration (``fit_hall``: ``magtwin calibrate fit --model sensor``).

    Attributes
    ----------
    values, sigmas : dict of str to float
        The parameters of ``NAMES`` (and the gain's, with one) and their standard errors (SI).
    correlations : ndarray
        Of the free parameters.
    condition_number : float
        Of the scaled normal matrix.
    residual_rms_before_T, residual_rms_after_T : float
        Of the readings (T).
    residuals_T : ndarray, shape (N, 3)
        After the fit.
    n_points : int
        Readings fitted.
    gain : ndarray, shape (3, 3), or None
        The fitted gain matrix.
    warnings : list of str
        What the fit is unsure of.
    """
    values: dict[str, float]
    sigmas: dict[str, float]
    correlations: np.ndarray
    condition_number: float
    residual_rms_before_T: float
    residual_rms_after_T: float
    residuals_T: np.ndarray  # (N, 3) after
    n_points: int
    gain: np.ndarray | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def rotation(self) -> np.ndarray:
        """The sensor rotation correction (world axes)."""
        return transform.Rotation.from_rotvec([self.values["rot_x_rad"], self.values["rot_y_rad"], self.values["rot_z_rad"]]).as_matrix()


def validate_data(Q, b_sensor_T, n_params: int, predicted_T=None) -> tuple[np.ndarray, np.ndarray]:
    Q = np.asarray(Q, float)
    b = np.asarray(b_sensor_T, float)
    if Q.ndim != 2 or Q.shape[1] != 6 or b.shape != (len(Q), 3):
        raise DataError(f"need 6 joints and 3 field components per point, got {Q.shape} and {b.shape}")
    if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(b))):
        bad = int(np.flatnonzero(~(np.isfinite(Q).all(1) & np.isfinite(b).all(1)))[0])
        raise DataError(f"point {bad + 1} has NaN or infinite values")
    if 3 * len(Q) <= n_params:
        raise DataError(f"{len(Q)} points give {3 * len(Q)} values for {n_params} parameters: give at least "
                        f"{n_params // 3 + 1} points (many more for useful uncertainties)")
    if predicted_T is not None:
        pred = np.max(np.abs(predicted_T))
        meas = np.max(np.abs(b))
        if meas < 2e-7 * 1e3 and pred > 1e-4:  # fed in tesla where mT was expected
            raise DataError(f"readings look like tesla (largest {meas * 1e3:.3g} after mT conversion, the twin "
                            f"predicts {pred * 1e3:.3g} mT): the columns must be in mT")
    return Q, b


def fit_hall(twin, Q, b_sensor_T, *, with_gain: bool = False) -> HallCalibration:
    """Fit the sensor pose, the polarization scale and the Hall offset (and a gain matrix) to Hall readings.

    Parameters
    ----------
    twin : Twin
        The nominal twin (sensor pose and magnet).
    Q : array_like, shape (N, 6)
        Joints (rad).
    b_sensor_T : array_like, shape (N, 3)
        Readings, sensor frame (T).
    with_gain : bool
        Also fit the chip's symmetric 3x3 gain and cross-axis matrix (``gain_matrix``); the sensor's rotation stays
        in the sensor pose.

    Returns
    -------
    HallCalibration
        The parameters, standard errors, correlations and warnings.
    """
    n_params = len(NAMES) + (len(GAIN_NAMES) if with_gain else 0)
    _, _, mpos, mrot = twin.magnet_poses(np.asarray(Q, float))
    bare_field = twin.field.__class__(twin.field.sources, np.zeros(3))
    p_nom, R_nom = twin.sensor_pos, twin.sensor_rot
    nominal_pred = bare_field.world(p_nom, mpos, mrot) @ R_nom + R_nom.T @ twin.field.background_T
    Q, b = validate_data(Q, b_sensor_T, n_params, nominal_pred)

    def predict(x):
        dp, rv, s, o = x[0:3], x[3:6], x[6], x[7:10]
        R = transform.Rotation.from_rotvec(rv).as_matrix() @ R_nom
        Bw = s * bare_field.world(p_nom + dp, mpos, mrot)
        B = Bw @ R  # R^T B per row
        if with_gain:
            B = B @ gain_matrix(x[10:16]).T
        return B + o

    scales = np.concatenate([SCALES, np.full(len(GAIN_NAMES), 0.01)]) if with_gain else SCALES
    x0 = np.concatenate([np.zeros(6), [1.0], np.zeros(3), np.zeros(len(GAIN_NAMES)) if with_gain else []])
    idx = np.arange(len(x0))

    def residuals(z):
        x = x0.copy()
        x[idx] = z * scales[idx]
        return (predict(x) - b).ravel() / 1e-4  # in units of 0.1 mT

    before = float(np.sqrt(np.mean((nominal_pred - b) ** 2)))
    fit = optimize.least_squares(residuals, x0[idx] / scales[idx], method="lm", xtol=1e-12, ftol=1e-12,
                                 max_nfev=100 * (len(idx) + 1))
    x = x0.copy()
    x[idx] = fit.x * scales[idx]
    return _calibration(fit, x, idx, scales, with_gain, before, len(Q))


def _calibration(fit, x, idx, scales, with_gain: bool, before: float, n: int) -> HallCalibration:
    """Values, sigmas, correlations and warnings of a finished least-squares fit."""
    r = fit.fun * 1e-4
    dof = max(1, r.size - len(idx))
    s2 = float(np.sum(r**2) / dof)
    J = fit.jac * 1e-4  # d residual (T) / d z
    JTJ = J.T @ J
    cov_z = np.linalg.pinv(JTJ) * s2
    sig = np.sqrt(np.clip(np.diag(cov_z), 0, None)) * scales[idx]
    d = np.sqrt(np.clip(np.diag(cov_z), 1e-300, None))
    corr = cov_z / np.outer(d, d)
    cond = float(np.linalg.cond(JTJ))
    names = NAMES + (GAIN_NAMES if with_gain else [])
    free_names = [names[i] for i in idx]
    warnings = []
    if cond > 1e8:
        warnings.append(f"normal matrix condition number {cond:.2g}: some parameters are not identifiable from this trajectory")
    for i in range(len(idx)):
        for j in range(i + 1, len(idx)):
            if abs(corr[i, j]) > 0.95:
                warnings.append(f"{free_names[i]} and {free_names[j]} are {corr[i, j]:+.3f} correlated on these "
                                f"poses: the fit fixes their combination; poses that move them differently (magtwin "
                                f"calibrate plan) separate them, more readings of the same poses do not")
    warnings += implausible_warnings(x)
    values = {n_: float(x[i]) for i, n_ in enumerate(names)}
    sigmas = {n_: 0.0 for n_ in names}
    sigmas.update({free_names[k]: float(sig[k]) for k in range(len(idx))})
    return HallCalibration(values, sigmas, corr, cond, before, float(np.sqrt(np.mean(r**2))), r.reshape(-1, 3),
                           n, gain_matrix(x[10:16]) if with_gain else None, warnings)


MIN_DISTINCT_POSES = 12  # a calibration fitted to fewer distinct poses is refused (calibration.calfile.MIN_POSES)
MISFIT_FRACTION = 0.25  # readings off the best sensor-model fit by a quarter of their size are another bench's


def check_calibration_data(twin, Q, b_sensor_T) -> HallCalibration:
    """DataError in one line, within seconds, when Hall data cannot make a calibration: fewer than
    MIN_DISTINCT_POSES distinct poses (twenty readings of one pose are one pose), or readings that no sensor pose,
    magnet strength and offset of this setup explain (random numbers, another bench's data, wrong units), which
    the whole-bench fit would chase for minutes. Returns the sensor-model fit it made to tell."""
    Q = np.asarray(Q, float)
    distinct = len(np.unique(np.round(Q, 6), axis=0))
    if distinct < MIN_DISTINCT_POSES:
        raise DataError(f"{distinct} distinct pose(s) in {len(Q)} readings: a calibration needs at least "
                        f"{MIN_DISTINCT_POSES} poses that turn and move the magnet (magtwin calibrate plan designs "
                        f"them); nothing written")
    quick = fit_hall(twin, Q, b_sensor_T)
    size = float(np.sqrt(np.mean(np.square(b_sensor_T))))
    if quick.residual_rms_after_T > max(MISFIT_FRACTION * size, 1e-3):
        raise DataError(f"the readings do not follow this setup's field: the best sensor pose leaves "
                        f"{quick.residual_rms_after_T * 1e3:.2f} mT RMS of readings {size * 1e3:.2f} mT RMS; are they "
                        f"this bench's (scene, magnet, the columns' order and units)? nothing written")
    return quick


def fit_frame_offsets(B_world_pred, b_sensor_T, sensor_rot, axes=(1, 2)) -> np.ndarray:
    """The seed paper's frame correction (Fig. 2A): the rotation of the sensor frame about the world axes
    ``axes`` (1, 2: its alpha_y and alpha_z offsets) that best maps the predicted world fields (N,3) onto the
    readings (N,3, sensor frame), as a rotation vector (3,). The fitted frame is ``exp(rotvec) @ sensor_rot``."""
    B_world_pred, b = np.asarray(B_world_pred, float), np.asarray(b_sensor_T, float)
    axes = list(axes)

    def residuals(x):
        rv = np.zeros(3)
        rv[axes] = x
        return (B_world_pred @ transform.Rotation.from_rotvec(rv).as_matrix() @ sensor_rot - b).ravel() / 1e-4

    fit = optimize.least_squares(residuals, np.zeros(len(axes)), method="lm", xtol=1e-14, ftol=1e-14)
    rv = np.zeros(3)
    rv[axes] = fit.x
    return rv


def predicted_sigmas(twin, Q, hall: HallModel = HallModel()) -> dict[str, float]:
    """Parameter standard errors a trajectory Q would give under the Hall model (noise and LSB / sqrt 12 per
    reading), from the Jacobian at the nominal parameters: for choosing a calibration trajectory before running
    it."""
    _, _, mpos, mrot = twin.magnet_poses(np.asarray(Q, float))
    bare = twin.field.__class__(twin.field.sources, np.zeros(3))
    p_nom, R_nom = twin.sensor_pos, twin.sensor_rot

    def predict(x):
        R = transform.Rotation.from_rotvec(x[3:6]).as_matrix() @ R_nom
        return (x[6] * bare.world(p_nom + x[0:3], mpos, mrot) @ R + x[7:10]).ravel()

    x0 = np.concatenate([np.zeros(6), [1.0], np.zeros(3)])
    J = np.empty((3 * len(Q), len(x0)))
    for i in range(len(x0)):
        h = SCALES[i] * 1e-3
        e = np.zeros(len(x0))
        e[i] = h
        J[:, i] = (predict(x0 + e) - predict(x0 - e)) / (2 * h)
    sigma2 = hall.sample_sigma_T**2
    cov = np.linalg.pinv(J.T @ J) * sigma2
    return {n: float(np.sqrt(max(cov[i, i], 0))) for i, n in enumerate(NAMES)}


def implausible_warnings(x) -> list[str]:
    """Warnings for fitted values a real bench does not have (the fit may still have converged)."""
    out = []
    rotation_deg = float(np.degrees(np.linalg.norm(x[3:6])))
    if rotation_deg > 20:
        out.append(f"the fitted sensor rotation is {rotation_deg:.0f} deg: more than a mounted sensor is off; check "
                   f"--sensor-rpy-deg and that the data belong to this setup")
    if not 0.9 <= x[6] <= 1.1:
        out.append(f"polarization scale {x[6]:.3f}: a magnet rarely differs from its grade by more than 10 %; "
                   f"check the magnet and the data's units")
    if np.linalg.norm(x[0:3]) > 0.02:
        out.append(f"the sensor is {np.linalg.norm(x[0:3]) * 1e3:.0f} mm from where the setup says: check --sensor-mm")
    return out


def read_hall_data(path) -> tuple[np.ndarray, np.ndarray]:
    """Hall data from a CSV with the columns ``q1..q6`` (rad) and ``bx_mT, by_mT, bz_mT`` (sensor frame).

    Parameters
    ----------
    path : str or Path
        The CSV (``magtwin runlog csv`` writes it).

    Returns
    -------
    Q : ndarray, shape (N, 6)
        Joints (rad).
    b : ndarray, shape (N, 3)
        Readings (T).
    """
    from calibration.nv.odmr import read_csv_columns

    cols = read_csv_columns(path, [*(f"q{i}" for i in range(1, 7)), "bx_mT", "by_mT", "bz_mT"])
    Q = np.column_stack([cols[f"q{i}"] for i in range(1, 7)])
    b = np.column_stack([cols["bx_mT"], cols["by_mT"], cols["bz_mT"]]) * 1e-3
    return Q, b
