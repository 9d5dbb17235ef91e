"""Registration of a scene file to the real table: the rigid correction that puts the file's apparatus where the
touched points say it is (``docs/scene_files.md`` section 4).

The correction turns the apparatus about the sample point c, then shifts it (world frame)::

    x_true = c + R (x_file - c) + t,     R = rpy_to_matrix(rotation), extrinsic x-y-z

A touch of a plane feature (point q, outward normal n in the file) at tip position p says p lies on the true
plane: ``r = n . (R^T (p - c - t) - (q - c))`` (one residual, metres). A touch of a point feature (a mark the tip
is put on) says p is the true point: ``r = R^T (p - c - t) - (q - c)`` (three residuals). A touch of a cylinder
(a point q on its axis, axis a, radius rho) says p is on its side: with ``l = R^T (p - c - t) - (q - c)``,
``r = |l - (a . l) a| - rho``. The tool meets a face with its flat front, not a point: a plane's residual adds
the face point nearest the plane, ``min_k n . R^T f_k`` (f_k the face's points relative to the tip), and a
cylinder's is the distance from the axis to the face along the approach d, ``|R^T d . (l - (a . l) a)| - rho``. The six parameters
(rotation vector, t) are fitted by least squares; touches whose residual is beyond ``OUTLIER_SIGMAS`` times the
robust spread of a first, soft-L1 fit are dropped (a slipped touch), at most a quarter of them, and the rest
fitted again by plain least squares. The covariance is
``s^2 (J^T J)^-1`` with s the larger of the residual rms and the stated repeatability.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from twin.core.errors import MagtwinError
from twin.model.scene_file import Touch

OUTLIER_SIGMAS = 4.0
MAX_RESIDUAL_RMS_MM = 1.0  # a fit worse than this is not a registration: a wrong feature, or a moved part
MIN_SPAN_MM = 5.0  # touched points closer to a line than this cannot fix a rotation


class RegistrationError(MagtwinError):
    """The touched points cannot register the scene."""


@dataclass(frozen=True)
class Registration:
    rotation_deg: np.ndarray  # extrinsic x-y-z about the sample point
    translation_m: np.ndarray
    about_m: np.ndarray
    residuals_m: np.ndarray  # per touch: plane distance, or point distance
    rejected: tuple[int, ...]
    covariance: np.ndarray  # (6, 6): rotation vector (rad), t (m)
    sigma_m: float

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) file world -> true world."""
        R = Rotation.from_euler("xyz", self.rotation_deg, degrees=True).as_matrix()
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = self.about_m + self.translation_m - R @ self.about_m
        return T

    @property
    def translation_sigma_mm(self) -> float:
        return float(np.sqrt(np.max(np.linalg.eigvalsh(self.covariance[3:, 3:])))) * 1e3

    @property
    def rotation_sigma_deg(self) -> float:
        return float(np.degrees(np.sqrt(np.max(np.linalg.eigvalsh(self.covariance[:3, :3])))))

    def position_sigma_mm(self, lever_m: float) -> float:
        """One sigma of where a point ``lever_m`` from the sample is (translation and rotation combined)."""
        return float(np.hypot(self.translation_sigma_mm, np.radians(self.rotation_sigma_deg) * lever_m * 1e3))


def correction_matrix(rotation_deg, translation_m, about_m) -> np.ndarray:
    """(4, 4) of the correction (turn about ``about_m``, then shift), the convention of :class:`Registration`."""
    return Registration(np.asarray(rotation_deg, float), np.asarray(translation_m, float), np.asarray(about_m, float),
                        np.zeros(0), (), np.zeros((6, 6)), 0.0).matrix


def _residuals(x, touches: list[Touch], about) -> np.ndarray:
    R = Rotation.from_rotvec(x[:3]).as_matrix()
    out = []
    for tc in touches:
        local = R.T @ (tc.measured_m - about - x[3:]) - (tc.nominal_m - about)
        if tc.kind == "plane":
            # A flat face tilted against the plane meets it with the edge nearest to it, not its centre.
            face = 0.0 if tc.face_offsets_m is None else float(np.min(tc.face_offsets_m @ R @ tc.normal))
            out.append([tc.normal @ local + face])
        elif tc.kind == "cylinder":
            radial = local - (tc.normal @ local) * tc.normal
            if tc.approach is None:  # a point tip: on the side
                out.append([np.linalg.norm(radial) - tc.radius_m])
            else:  # a flat face: tangent to the side, at the radius from the axis along the approach
                out.append([abs((R.T @ tc.approach) @ radial) - tc.radius_m])
        else:
            out.append(local)
    return np.concatenate(out)


def _per_touch(r: np.ndarray, touches: list[Touch]) -> np.ndarray:
    out, k = [], 0
    for tc in touches:
        n = 3 if tc.kind == "point" else 1
        out.append(float(np.linalg.norm(r[k:k + n])))
        k += n
    return np.array(out)


def check_geometry(touches: list[Touch]) -> None:
    """RegistrationError (one line) when the touches cannot fix six degrees of freedom."""
    if len(touches) < 3:
        raise RegistrationError(f"{len(touches)} touched point(s): a registration needs at least 3 non-collinear "
                                f"points (touch more features)")
    P = np.array([t.measured_m for t in touches])
    s = np.linalg.svd(P - P.mean(0), compute_uv=False)
    if s[1] / np.sqrt(len(P)) * 1e3 < MIN_SPAN_MM:
        raise RegistrationError(f"the {len(P)} touched points lie on a line (spread across it "
                                f"{s[1] / np.sqrt(len(P)) * 1e3:.1f} mm < {MIN_SPAN_MM:g} mm): a turn about it "
                                f"is not measured; touch features off that line")


def _solve(touches, about, x0, robust_scale_m: float | None = None):
    """Least squares over (rotation vector, t); with ``robust_scale_m`` a soft-L1 loss of that scale, so that one
    slipped touch does not drag the others (what the outlier test looks at)."""
    if robust_scale_m:
        sol = least_squares(_residuals, x0, args=(touches, about), method="trf", loss="soft_l1",
                            f_scale=robust_scale_m, xtol=1e-12, ftol=1e-12)
    else:
        sol = least_squares(_residuals, x0, args=(touches, about), method="lm", xtol=1e-12, ftol=1e-12)
    s = np.linalg.svd(sol.jac, compute_uv=False)
    if len(s) < 6 or s[-1] < 1e-9 * max(s[0], 1e-12) or s[-1] < 1e-6:
        raise RegistrationError("the touched features do not fix the scene's pose (their normals do not span "
                                "three directions, or too few points): add touches on faces facing other ways")
    return sol


def fit_registration(touches: list[Touch], about_m, sigma_m: float = 2e-4,
                     max_rms_mm: float = MAX_RESIDUAL_RMS_MM) -> Registration:
    """The rigid correction from ``touches`` (see the module docstring), with outliers rejected.

    Parameters
    ----------
    touches : list of Touch
    about_m : (3,) array
        The sample point the rotation turns about (world, m).
    sigma_m : float
        The tip's repeatability (sd per axis, m): the floor of the residual scale.
    max_rms_mm : float
        Refused beyond this residual rms after rejection.
    """
    about = np.asarray(about_m, float)
    check_geometry(touches)
    robust = _solve(touches, about, np.zeros(6), robust_scale_m=3 * sigma_m)
    per = _per_touch(robust.fun, touches)
    scale = max(1.4826 * float(np.median(per)), sigma_m)
    rejected = [int(i) for i in np.argsort(-per)[: len(touches) // 4] if per[i] > OUTLIER_SIGMAS * scale]
    keep = [i for i in range(len(touches)) if i not in rejected]
    if len(keep) < 3:
        raise RegistrationError(f"only {len(keep)} of {len(touches)} touches agree with each other")
    sol = _solve([touches[i] for i in keep], about, robust.x)
    x = sol.x
    rms = float(np.sqrt(np.mean(sol.fun ** 2)))
    if rms * 1e3 > max_rms_mm:
        raise RegistrationError(f"residual rms {rms * 1e3:.2f} mm after the fit exceeds {max_rms_mm:g} mm: a "
                                f"feature is not where the file says on its part, or a part moved on its own")
    s = max(rms, sigma_m)
    cov = s ** 2 * np.linalg.inv(sol.jac.T @ sol.jac)
    all_res = _per_touch(_residuals(x, touches, about), touches)
    rot = Rotation.from_rotvec(x[:3]).as_euler("xyz", degrees=True)
    return Registration(rot, x[3:].copy(), about, all_res, tuple(sorted(rejected)), cov, s)
