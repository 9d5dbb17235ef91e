"""The closed-loop finish with the NV itself (docs/calibration.md section 7): once the field is along the fitted
NV axis, what angle is left is measured by the NV's own ODMR lines, and a few probing fields around the axis
drive it down. SI: tesla, hertz, radians.

Aligned fields teach little (the lines move with the square of a small misalignment), so each round probes
fields tilted by ``PROBE_RAD`` from the current axis at a few azimuths, plus the axis itself, and fits the axis
and the field's scale to their lines near the current estimate (``fit_axis_near``). The fields entered are the
ones the twin believes it made: the twin's error at these nearby poses is nearly the same for all of them, so
the fitted axis is where the *twin's* field must point for the *true* field to lie along the NV, and the scale
(the lines' |B| over the twin's at the axis, gamma being known) corrects the magnitude too: the ODMR is an absolute
magnetometer where a Hall chip is only as good as its gain.

It applies where an NV is at the sample and its lines can be measured at will; the Hall finish
(``bridge.refine``) where a Hall chip is.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from calibration.nv.spin import D_HZ, GAMMA_HZ_PER_T, lines_for_lab_fields
from twin.core.rotations import angle_between, cone_directions, perpendicular_basis

PROBE_RAD = math.radians(30.0)
AZIMUTHS = 4
ROUNDS = 2
SIGNIFICANT = 3.0


@dataclass
class NVFinish:
    """What the NV's closed-loop finish did (``nv_finish``).

    Attributes
    ----------
    axis : ndarray, shape (3,)
        The axis the field was finally set along (sensor frame).
    scale : float
        The field's true over believed magnitude, from the lines.
    sigma_rad : float
        The last round's 1-sigma cone (rad).
    angle_before_rad : float
        The misalignment the first round saw (rad).
    rounds : list of dict
        Each round's axis, scale, sigma and whether it moved.
    """

    axis: np.ndarray
    scale: float
    sigma_rad: float
    angle_before_rad: float
    rounds: list[dict] = field(default_factory=list)


def fit_axis_near(B_T, nu_Hz, axis0, *, D=D_HZ, Pi=0.0, gamma=GAMMA_HZ_PER_T) -> tuple[np.ndarray, np.ndarray, float]:
    """(axis, scales (N,), 1-sigma cone in rad): the NV axis near ``axis0`` and, for each field, the scale k_i
    whose lines at k_i B_i (B_T (N, 3), sensor frame) best match ``nu_Hz`` (N, 2). Least squares on a tilt of
    axis0 (2 angles) and the N scales: the twin's directions are trusted, not its magnitudes, which the lines
    measure themselves (a 0.5 % magnitude error read as an angle would move a 15 deg probe by a degree)."""
    B, nu = np.asarray(B_T, float), np.asarray(nu_Hz, float)
    a0 = np.asarray(axis0, float) / np.linalg.norm(axis0)
    e1, e2 = perpendicular_basis(a0)

    def axis(p):
        n = a0 + p[0] * e1 + p[1] * e2
        return n / np.linalg.norm(n)

    def residuals(p):
        return ((lines_for_lab_fields(p[2:, None] * B, axis(p), D, Pi, gamma) - nu) / 1e6).ravel()

    fit = least_squares(residuals, np.concatenate([[0.0, 0.0], np.ones(len(B))]), method="lm", xtol=1e-12,
                        ftol=1e-12)
    dof = max(1, fit.fun.size - len(fit.x))
    cov = np.linalg.pinv(fit.jac.T @ fit.jac) * max(2 * fit.cost / dof, 1e-6)
    return axis(fit.x), fit.x[2:], float(np.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)))


def nv_finish(apply, axis0, magnitude_T: float, *, D=D_HZ, Pi=0.0, gamma=GAMMA_HZ_PER_T, rounds: int = ROUNDS,
              probe_rad: float = PROBE_RAD, azimuths: int = AZIMUTHS) -> NVFinish:
    """Align the field with the NV from its own lines: probing fields around the axis, the axis refitted near its
    estimate, the field set again (``docs/calibration.md`` section 7).

    Parameters
    ----------
    apply : callable
        ``apply(B_sensor_T) -> (B_believed_T, lines_Hz)``: sets the field as the twin makes it and returns the field
        the twin believes is there and the two measured lines.
    axis0 : array_like, shape (3,)
        The fitted NV axis, sensor frame (its sign is the side the field is set on).
    magnitude_T : float
        |B| wanted (T).
    D, Pi, gamma : float
        The NV's constants (Hz, Hz, Hz/T).
    rounds : int
        Probing rounds at most (a round moves the axis only when the misalignment it sees exceeds ``SIGNIFICANT``
        times its own uncertainty).
    probe_rad : float
        The probes' tilt from the axis (rad).
    azimuths : int
        Probes per round.

    Returns
    -------
    NVFinish
        The final axis and scale; the last ``apply`` was the field along it.
    """
    n = np.asarray(axis0, float) / np.linalg.norm(axis0)
    scale, sigma, history, before = 1.0, math.inf, [], None
    for k in range(rounds):
        dirs = np.vstack([n, cone_directions(n, probe_rad, np.arange(azimuths) * 2 * np.pi / azimuths)])
        believed, lines = zip(*(apply(magnitude_T / scale * d) for d in dirs))
        n_new, scales, sigma = fit_axis_near(np.array(believed), np.array(lines), n, D=D, Pi=Pi, gamma=gamma)
        seen = float(angle_between(believed[0], n_new))
        before = seen if before is None else before
        moved = seen > SIGNIFICANT * sigma
        n, scale = (n_new if moved else n), float(scales[0])  # scale: true over believed along the axis
        history.append({"round": k + 1, "axis": n.round(9).tolist(), "scale": scale, "sigma_deg": math.degrees(sigma),
                        "seen_deg": math.degrees(seen), "moved": moved})
        if not moved:
            break
    apply(magnitude_T / scale * n)
    return NVFinish(n, scale, sigma, before if before is not None else 0.0, history)
