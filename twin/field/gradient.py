"""The field's gradient tensor at an observer, G[i, j] = dB_i / dx_j (T/m), for N magnet poses at once.

Two methods, one per field model (docs/field.md section 10):

* ``dipole``: the closed form, G = 3 mu0 / (4 pi r^5) [(m . r) I + m r^T + r m^T - 5 (m . r) r r^T / r^2];
* ``exact``: a sixth-order central difference of the closed-form field of the solids (``STENCIL``), with a step of
  3 % of the observer's gap to the magnet's bounding sphere. Its truncation error is of order (h / gap)^6, below
  1e-7 of |G|; what is left is the closed forms' own precision (about 1e-6 of |G| for an observer far out near
  the axis of a hole's cylinder, where magpylib's cylinder formula loses digits). magpylib's maintainers
  recommend differences for gradients; its closed forms have no derivative of their own.

Outside the magnets B is divergence- and curl-free, so G is symmetric and traceless; ``tests/test_gradient.py``
checks both, and checks G against plain magpylib objects.
"""
from __future__ import annotations

import numpy as np

from twin.bench.magnet import MU0
from twin.field.sources import FieldModel, ToolField

STEP_OF_GAP = 0.03  # the difference step as a fraction of the observer's gap to the magnet's bounding sphere
MIN_STEP_OF_DISTANCE = 1e-4  # the smallest step, of the distance to the magnet's centre (inside its bounding sphere)
# the sixth-order central difference: f' = [45 (f1 - f-1) - 9 (f2 - f-2) + (f3 - f-3)] / (60 h)
STENCIL = np.array([45.0, -9.0, 1.0]) / 60


def dipole_gradient(moment_world: np.ndarray, observers: np.ndarray, dipole_pos: np.ndarray) -> np.ndarray:
    """The point dipole's gradient tensor, G[n, i, j] = dB_i / dx_j (T/m).

    Parameters
    ----------
    moment_world : ndarray, shape (N, 3)
        Dipole moments (A m^2).
    observers, dipole_pos : ndarray, shape (N, 3)
        Observer points and dipole positions (m).

    Returns
    -------
    ndarray, shape (N, 3, 3)

    Examples
    --------
    >>> import numpy as np
    >>> from twin.field.gradient import dipole_gradient
    >>> G = dipole_gradient(np.array([[0, 0, 1.0]]), np.array([[0, 0, 0.1]]), np.zeros((1, 3)))
    >>> float(np.round(G[0, 2, 2] * 1e3, 3))  # mT/m on the axis: dBz/dz = -3 mu0 m / (2 pi r^4)
    -6.0
    """
    r = np.asarray(observers, float) - np.asarray(dipole_pos, float)
    m = np.asarray(moment_world, float)
    r2 = np.sum(r * r, axis=-1)[:, None, None]
    mr = np.sum(m * r, axis=-1)[:, None, None]
    outer = m[:, :, None] * r[:, None, :] + r[:, :, None] * m[:, None, :]
    rr = r[:, :, None] * r[:, None, :]
    return 3 * MU0 / (4 * np.pi * r2 ** 2.5) * (mr * np.eye(3) + outer - 5 * mr * rr / r2)


def bounding_radius_m(field: ToolField) -> float:
    """The radius of a sphere about the magnet frame's origin that holds every solid of the tool (m)."""
    s = field.sources
    half = np.linalg.norm(s.dimensions, axis=1) / 2  # half the diagonal (a cuboid's, a cylinder's D-by-L section)
    return float(np.max(np.linalg.norm(s.positions, axis=1) + half))


def field_gradient(field: ToolField, observers, magnet_pos, magnet_rot, model: FieldModel = "exact") -> np.ndarray:
    """G[n, i, j] = dB_i / dx_j (T/m, world frame) at observers (N, 3) for N magnet poses ((N, 3), (N, 3, 3)).

    The background is constant and drops out. Observers inside the magnet's bounding sphere (beside a face) get a
    step of ``MIN_STEP_OF_DISTANCE`` of their distance to the magnet's centre."""
    magnet_pos = np.atleast_2d(np.asarray(magnet_pos, float))
    magnet_rot = np.asarray(magnet_rot, float).reshape(-1, 3, 3)
    n = max(len(magnet_pos), len(magnet_rot))
    observers = np.broadcast_to(np.asarray(observers, float), (n, 3))
    magnet_pos, magnet_rot = np.broadcast_to(magnet_pos, (n, 3)), np.broadcast_to(magnet_rot, (n, 3, 3))
    if model == "dipole":
        m_world = np.einsum("nij,j->ni", magnet_rot, field.sources.moment_vector)
        return dipole_gradient(m_world, observers, magnet_pos + magnet_rot @ field.sources.centre)
    distance = np.linalg.norm(observers - magnet_pos, axis=1)
    h = np.maximum(STEP_OF_GAP * (distance - bounding_radius_m(field)), MIN_STEP_OF_DISTANCE * distance)  # (N,)
    # offsets +-h, +-2h, +-3h along each axis: 18 observers per pose, one field evaluation for all
    unit = np.concatenate([k * sign * np.eye(3) for k in (1, 2, 3) for sign in (1, -1)])  # (18, 3)
    shifted = observers[:, None, :] + h[:, None, None] * unit[None]
    B = field.world(shifted.reshape(-1, 3), np.repeat(magnet_pos, 18, 0), np.repeat(magnet_rot, 18, 0),
                    "exact").reshape(n, 3, 2, 3, 3)  # (pose, k, sign, axis j, component i)
    diff = B[:, :, 0] - B[:, :, 1]  # f(x + k h e_j) - f(x - k h e_j): (pose, k, j, i)
    return np.einsum("k,nkji->nij", STENCIL, diff) / h[:, None, None]


def in_frame(G_world: np.ndarray, frame_rot: np.ndarray) -> np.ndarray:
    """G in a frame of rotation R (frame -> world), both B and x in it: R^T G R, for (..., 3, 3)."""
    R = np.asarray(frame_rot, float)
    return np.einsum("ki,...kl,lj->...ij", R, G_world, R)
