"""Online estimate of a moving NV axis from ODMR lines: a recursive Bayesian (particle) filter on the sphere,
and the choice of the next field (docs/nv.md section 7).

State: the axis n (unit vector; n and -n are the same NV). Prediction: rotational diffusion with the model's D
(``calibration.nv.motion.diffuse``). Update: the likelihood of both measured lines against the exact lines
of the NV Hamiltonian at the known field (Pi and the strain azimuth as the NV model has them; Pi = 0 makes the
lines depend on the angle between B and n only). Resampling (systematic) when the effective sample size falls
below half, with a small jitter so that copies spread.

Why a particle filter: the lines depend on the angle between B and n through cos^2, so at a field along the
estimate a small error is invisible to first order (an EKF's Jacobian vanishes there) and the posterior is
not Gaussian. The next field trades the angle it costs now against what it will teach: among the estimate and
fields turned off it by psi at several azimuths, the one minimising E[angle to n] + weight * (expected
posterior RMS cone), the expectation from the particles' own predicted lines (an ensemble Kalman step); the
weight grows with the number of steps the knowledge lasts (``horizon``), so a still NV is probed until it is
pinned down, and a fast one only as far as its diffusion makes worth while.
"""
from __future__ import annotations

import math

import numpy as np

from calibration.nv.motion import diffuse
from calibration.nv.spin import D_HZ, GAMMA_HZ_PER_T, transition_frequencies
from twin.core.rotations import cone_directions, perpendicular_basis

PROBE_OFFSETS_RAD = np.radians([0.0, 1.0, 2.0, 3.0, 5.0, 8.0])
PROBE_AZIMUTHS = 6
SCORING_PARTICLES = 600
MAX_HORIZON = 20.0


def lines_at(B_lab, axes, D=D_HZ, gamma=GAMMA_HZ_PER_T) -> np.ndarray:
    """Lines (N,2) of NVs with axes (N,3) in the lab field B_lab (3,), Pi = 0: they depend on B.n only; for
    fields (K,3), lines (K,N,2) in one batched eigenvalue call."""
    B = np.asarray(B_lab, float)
    mag = np.linalg.norm(B, axis=-1)[..., None]
    c = np.clip(np.abs(B @ np.asarray(axes, float).T) / mag, 0, 1)
    B_nv = np.stack([mag * np.sqrt(1 - c**2), np.zeros_like(c), mag * c], axis=-1)
    return transition_frequencies(B_nv, D, 0.0, gamma)


class AxisTracker:
    """The particle filter on the sphere that follows a tumbling NV axis from ODMR lines (``docs/nv.md`` section 7).

    Parameters
    ----------
    axis0 : array_like, shape (3,)
        The first estimate of the axis (sensor frame).
    sigma0_rad : float
        Its 1-sigma per tangent component (rad).
    D_rad2_per_s : float
        The rotational diffusion the filter assumes (<theta^2> = 4 D t).
    sigma_Hz : float
        The ODMR line noise (Hz).
    n_particles : int
        Particles on the sphere.
    seed : int
        Of the filter's draws.
    D_Hz, gamma : float
        The NV's zero-field splitting (Hz) and gyromagnetic ratio (Hz/T).
    """

    def __init__(self, axis0, sigma0_rad: float, D_rad2_per_s: float, sigma_Hz: float, *, n_particles: int = 3000,
                 seed: int = 0, D_Hz=D_HZ, gamma=GAMMA_HZ_PER_T):
        self.rng = np.random.default_rng(seed)
        self.D, self.sigma_Hz, self.D_Hz, self.gamma = D_rad2_per_s, sigma_Hz, D_Hz, gamma
        n0 = np.asarray(axis0, float) / np.linalg.norm(axis0)
        self.particles = diffuse(np.repeat(n0[None], n_particles, 0), sigma0_rad**2 / 2, 1.0, self.rng)
        self.weights = np.full(n_particles, 1.0 / n_particles)
        self._estimate = n0

    # --- filter ---------------------------------------------------------------------------------------------
    def predict(self, dt_s: float) -> None:
        if dt_s > 0 and self.D > 0:
            self.particles = diffuse(self.particles, self.D, dt_s, self.rng)

    def update(self, B_lab, nu_Hz) -> None:
        """Weigh the particles by the likelihood of the two measured lines ``nu_Hz`` at field ``B_lab`` (T)."""
        r = (lines_at(B_lab, self.particles, self.D_Hz, self.gamma) - np.asarray(nu_Hz, float)) / self.sigma_Hz
        log_w = np.log(self.weights + 1e-300) - 0.5 * np.sum(r**2, axis=1)
        w = np.exp(log_w - log_w.max())
        self.weights = w / w.sum()
        self._estimate = self._principal_axis()
        if 1.0 / np.sum(self.weights**2) < 0.5 * len(self.weights):
            self._resample()

    def _resample(self) -> None:
        n = len(self.weights)
        positions = (self.rng.uniform() + np.arange(n)) / n
        index = np.minimum(np.searchsorted(np.cumsum(self.weights), positions), n - 1)
        jitter = max(self.cone_rms_rad * 0.1, 1e-5)
        self.particles = diffuse(self.particles[index], jitter**2 / 2, 1.0, self.rng)
        self.weights = np.full(n, 1.0 / n)

    def _principal_axis(self) -> np.ndarray:
        """The weighted principal axis of the particles (n and -n alike), signed like the last estimate."""
        M = (self.particles * self.weights[:, None]).T @ self.particles
        v = np.linalg.eigh(M)[1][:, -1]
        return v if v @ self._estimate >= 0 else -v

    # --- what the filter says -------------------------------------------------------------------------------
    @property
    def estimate(self) -> np.ndarray:
        return self._estimate.copy()

    @property
    def cone_rms_rad(self) -> float:
        """The radial RMS of the posterior: sqrt(E[angle(n, estimate)^2])."""
        ang = np.arccos(np.clip(np.abs(self.particles @ self._estimate), 0, 1))
        return float(np.sqrt(np.sum(self.weights * ang**2)))

    # --- the next field -------------------------------------------------------------------------------------
    def candidate_directions(self) -> np.ndarray:
        """The estimate and directions turned off it by each probe offset at ``PROBE_AZIMUTHS`` azimuths."""
        out = [self._estimate[None]]
        for i, psi in enumerate(PROBE_OFFSETS_RAD[1:]):
            # every offset but the first turned by half a step, so neighbouring rings do not line up
            phase = 0.5 * (i > 0)
            out.append(cone_directions(self._estimate, psi, 2 * np.pi * (np.arange(PROBE_AZIMUTHS) + phase)
                                       / PROBE_AZIMUTHS))
        return np.vstack(out)

    def horizon(self, step_s: float) -> float:
        """For how many steps what is learnt now keeps its worth: a tenth of the steps diffusion (4 D t) takes
        to grow the cone's variance again, between 1 and ``MAX_HORIZON`` (a still NV: the most). The tenth:
        measured on simulated paths, a tumbling NV is followed best with a one-step lookahead."""
        growth = 4 * self.D * step_s
        return float(np.clip(self.cone_rms_rad**2 / (10 * growth), 1.0, MAX_HORIZON)) if growth > 0 else MAX_HORIZON

    def score(self, directions: np.ndarray, field_T: float, weight: float = 1.0) -> np.ndarray:
        """E[angle(direction, n)] + weight * (expected posterior RMS cone) for each direction (rad)."""
        k = self.rng.choice(len(self.weights), SCORING_PARTICLES, p=self.weights)
        n = self.particles[k] * np.sign(self.particles[k] @ self._estimate)[:, None]
        e1, e2 = perpendicular_basis(self._estimate[None])
        t = np.stack([n @ e1[0], n @ e2[0]], axis=1)
        t -= t.mean(0)
        P = t.T @ t / len(t)
        out = np.empty(len(directions))
        lines = lines_at(np.asarray(directions) * field_T, n, self.D_Hz, self.gamma)  # (K, particles, 2)
        for i, d in enumerate(directions):
            h = lines[i] - lines[i].mean(0)
            S = h.T @ h / len(h) + np.eye(2) * self.sigma_Hz**2
            C = t.T @ h / len(h)
            post = P - C @ np.linalg.solve(S, C.T)
            angle = np.mean(np.arccos(np.clip(np.abs(n @ d), 0, 1)))
            out[i] = angle + weight * math.sqrt(max(np.trace(post), 0.0))
        return out
