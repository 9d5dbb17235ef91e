"""The seed paper's Fig. 4 workflow in simulation, and an adaptive alternative.

A hidden NV axis at the sensor point. For each robot pose: the true field from the twin, ODMR simulated on the
hidden NV and fitted (two Lorentzians), the field the fit assumes (by default the Hall model's reading of the
true field, as if the Hall chip sat where the NV is; with ``known_field``, what the lab knows: a calibrated
twin's prediction at the joints the arm reported), then the NV fit.

* Trajectory 1: alpha_y = 20 deg, alpha_z in 5 deg steps, six poses (the paper's); Trajectory 2: the same arc
  in 2 deg steps.
* Adaptive (beyond the paper): start from three poses, then repeatedly take the candidate pose that most
  shrinks the orientation uncertainty (largest determinant of the Fisher information of (alpha_y, alpha_z),
  the D-optimal choice at the current estimate), until the 1-sigma cone is below 1 deg.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibration.nv.axis import NVFit, angular_error, fit_nv_axis
from calibration.nv.odmr import fit_resonances
from calibration.nv.spin import D_HZ, GAMMA_HZ_PER_T, lines_for_lab_fields, nv_frame, simulate_spectrum
from twin.bench.hall_model import HallModel


@dataclass(frozen=True)
class Measurement:
    q: np.ndarray
    B_true: np.ndarray  # lab (sensor) frame, T
    B_hall: np.ndarray
    lines_Hz: np.ndarray  # fitted from the simulated spectrum


@dataclass
class NVExperiment:
    twin: object
    axis: np.ndarray  # hidden NV axis, sensor frame
    D: float = D_HZ
    Pi: float = 0.0
    gamma: float = GAMMA_HZ_PER_T
    hall: HallModel = HallModel()
    hall_samples: int = 16
    seed: int = 0
    freqs_Hz: np.ndarray = field(default_factory=lambda: np.arange(2.55e9, 3.19e9, 0.4e6))
    known_field: object = None  # q -> the field (T, sensor frame) the lab believes is at the NV
    rng: np.random.Generator = field(init=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.axis = np.asarray(self.axis, float) / np.linalg.norm(self.axis)

    def measure(self, q, q_known=None) -> Measurement:
        """ODMR at the arm's true joints ``q``; the field the fit assumes from ``q_known`` (the joints the arm
        reported; default q) when there is a ``known_field``."""
        B = self.twin.state(q).B_sensor
        lines = self.lines(B)
        if self.known_field is not None:
            return Measurement(np.asarray(q), B, np.asarray(self.known_field(q if q_known is None else q_known)), lines)
        return Measurement(np.asarray(q), B, self.hall.reading(B, self.hall_samples, self.rng), lines)

    def lines(self, B_sensor_T) -> np.ndarray:
        """The two ODMR lines (Hz) fitted from a simulated spectrum of the hidden NV in field B (sensor frame)."""
        spectrum = simulate_spectrum(np.asarray(B_sensor_T) @ nv_frame(self.axis), self.freqs_Hz, D=self.D,
                                     Pi=self.Pi, gamma=self.gamma, rng=self.rng)
        return fit_resonances(self.freqs_Hz, spectrum).nu_Hz

    def fit(self, measurements) -> NVFit:
        B = np.array([m.B_hall for m in measurements])
        nu = np.array([m.lines_Hz for m in measurements])
        return fit_nv_axis(B, nu, D=self.D, Pi=self.Pi, gamma=self.gamma)

    def error(self, fit: NVFit) -> float:
        return angular_error(fit.axis, self.axis)


def cone_sigma(fit: NVFit) -> float:
    return fit.sigma_cone


def _information(axis_estimate, B_dirs, mags, D, Pi, gamma, sigma_Hz=0.2e6):
    """Fisher information of (alpha_y, alpha_z) from lines at fields B (numeric Jacobian)."""
    from twin.field.targets import angles, direction

    ay, az = angles(axis_estimate)
    h = 1e-5

    def lines(a, b):
        return lines_for_lab_fields(B_dirs * mags[:, None], direction(a, b), D, Pi, gamma)

    J = np.stack([(lines(ay + h, az) - lines(ay - h, az)) / (2 * h),
                  (lines(ay, az + h) - lines(ay, az - h)) / (2 * h)], axis=-1).reshape(-1, 2)
    return J.T @ J / sigma_Hz**2


def run_adaptive(exp: NVExperiment, candidates, start: list, target_rad=np.radians(1.0), max_points: int = 20,
                 min_points: int = 5):
    """candidates: list of joint configurations (reachable, free). Returns (measurements, fits). Stops when
    the 1-sigma cone is below ``target_rad`` with at least ``min_points`` (so the residuals can show a wrong
    minimum: with 3 points the fit is exactly determined) and no ambiguity."""
    meas = [exp.measure(q) for q in start]
    fits = [exp.fit(meas)]
    cand_B = np.array([exp.twin.state(q).B_sensor for q in candidates])
    used = set()

    def done(fit):
        return cone_sigma(fit) <= target_rad and len(meas) >= min_points and not fit.ambiguous

    while not done(fits[-1]) and len(meas) < max_points:
        est = fits[-1].axis
        B_have = np.array([m.B_hall for m in meas])
        F = _information(est, B_have / np.linalg.norm(B_have, axis=1)[:, None], np.linalg.norm(B_have, axis=1),
                         exp.D, exp.Pi, exp.gamma)
        scores = []
        for k, B in enumerate(cand_B):
            if k in used:
                scores.append(-np.inf)
                continue
            Fk = _information(est, B[None] / np.linalg.norm(B), np.array([np.linalg.norm(B)]), exp.D, exp.Pi, exp.gamma)
            scores.append(np.linalg.det(F + Fk))
        k = int(np.argmax(scores))
        used.add(k)
        meas.append(exp.measure(candidates[k]))
        fits.append(exp.fit(meas))
    return meas, fits
