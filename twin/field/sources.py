"""Field of the magnet tool: a functional core on arrays, SI units (m, T, A m^2).

Sources are described in the **magnet frame** (origin at the centre of the stack, axes = tool axes; the
magnetisation along x for the axial tools, along y or z for the transverse ones). A tool is the solids its
magnets' shape gives (``twin.bench.shapes``: a cylinder and its hole, a cuboid), all of one shape, so every
evaluation of N magnet poses is one call of that shape's magpylib kernel over N x (number of solids) instances:
no Python loop over poses.

Derivation (docs/field.md sections 2-3) of the frame handling: a solid k sits at x_k with rotation R_k in the
magnet frame, the magnet at p with rotation R in the world. An observer o is at u_k = R_k^T (R^T (o - p) - x_k)
in the solid's frame, and the field there, B_k(u_k), turns back as B = R sum_k R_k B_k(u_k).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from twin.bench.magnet import MU0, ToolSpec
from twin.bench.shapes import MagnetShape
from twin.core.lazy import lazy_module

transform = lazy_module("scipy.spatial.transform")  # scipy.spatial costs 0.3 s: imported on first use

magpy = lazy_module("magpylib")

FieldModel = Literal["exact", "dipole"]

@dataclass(frozen=True)
class MagnetSources:
    """k solids of one shape in the magnet frame: positions (k,3), rotations (k,3,3) (solid -> magnet frame),
    dimensions (k, d) as the shape's magpylib kernel takes them, and polarizations in each solid's own frame
    (k,3); ``shape`` is their ``twin.bench.shapes.MagnetShape``."""

    positions: np.ndarray
    rotations: np.ndarray
    dimensions: np.ndarray
    polarizations: np.ndarray
    shape: type[MagnetShape]
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))  # where the dipole model puts the moment

    def __len__(self) -> int:
        return len(self.positions)

    @property
    def kind(self) -> str:
        return self.shape.name

    @property
    def volumes(self) -> np.ndarray:
        return self.shape.volumes(self.dimensions)

    @property
    def moment_vector(self) -> np.ndarray:
        """Total dipole moment in the magnet frame, sum of M V over the sources."""
        pol_magnet = np.einsum("kij,kj->ki", self.rotations, self.polarizations)
        return (pol_magnet * self.volumes[:, None]).sum(0) / MU0


def tool_sources(tool: ToolSpec) -> MagnetSources:
    """The tool's sources in the magnet frame, seated as ``tool.seat`` says."""
    sources = _nominal_sources(tool)
    return sources if tool.seat.is_ideal else seated(sources, tool.seat)


def seated(sources: MagnetSources, seat) -> MagnetSources:
    """``sources`` moved by a ``twin.bench.magnet.MagnetSeat``: every source turned by the tilt about the stack's centre
    and shifted by the offset, every polarization turned by the magnetisation error (in the tilted frame).

    A source k at x_k with rotation R_k and own-frame polarization p_k becomes x_k' = T x_k + o, R_k' = T R_k,
    p_k' = R_k^T M R_k p_k (T the tilt, M the magnetisation error): its magnet-frame polarization is T M R_k p_k."""
    return moved_sources(sources, np.asarray(seat.offset_m, float), transform.Rotation.from_rotvec(seat.tilt_rotvec).as_matrix(),
                         transform.Rotation.from_rotvec(seat.magnetisation_rotvec).as_matrix())


def moved_sources(sources: MagnetSources, offset: np.ndarray, T: np.ndarray, M: np.ndarray,
                  scale: float = 1.0) -> MagnetSources:
    """``seated`` with the offset (3,), tilt T (3,3) and magnetisation error M (3,3) as arrays, and every
    polarization times ``scale``: what a calibration fit evaluates for each trial of its parameters."""
    rot = np.einsum("ij,kjl->kil", T, sources.rotations)
    pol = np.einsum("kji,jl,klm,km->ki", sources.rotations, M, sources.rotations, sources.polarizations)
    return replace(sources, positions=sources.positions @ T.T + offset, rotations=rot, polarizations=pol * scale,
                   centre=sources.centre @ T.T + offset)


def _nominal_sources(tool: ToolSpec) -> MagnetSources:
    """Each magnet's solids (its shape's ``sources``) at its place in the stack, centred on the magnet frame."""
    m = tool.magnet
    J = m.polarization_T * tool.polarization_direction  # magnet frame
    solids = [solid for i in range(tool.count)
              for solid in m.shape_class.sources(m, J, np.array([(i - (tool.count - 1) / 2) * m.extent_x_m, 0, 0.0]))]
    positions, rotations, dimensions, polarizations = (np.array([s[j] for s in solids], float) for j in range(4))
    return MagnetSources(positions, rotations, dimensions, polarizations, m.shape_class)


def solid_field(sources: MagnetSources, observers: np.ndarray, magnet_pos: np.ndarray,
                   magnet_rot: np.ndarray) -> np.ndarray:
    """Exact B (T, world frame) at ``observers`` (N,3) for N magnet poses (positions (N,3), rotations (N,3,3)),
    of solids of any shape (the sources' kernel).

    Observers are moved into each solid's own frame here (two small matrix products), so magpylib gets
    sources at the origin with no orientation: this skips N x k scipy Rotation objects, the costliest part of
    a posed call, and leaves one magpylib kernel call for all N x k instances."""
    return solid_fields([(sources, observers, magnet_pos, magnet_rot)])[0]


def solid_fields(cases: list[tuple]) -> list[np.ndarray]:
    """``solid_field`` for several (sources, observers, magnet_pos, magnet_rot) cases of one kind of source
    in one magpylib kernel call: a kernel call costs about as much as a few thousand instances, so a fit's
    finite-difference trials, each a different geometry, are evaluated together."""
    shapes = {c[0].shape for c in cases}
    if len(shapes) != 1:
        raise ValueError(f"one shape of source per call, got {sorted(s.name for s in shapes)}")
    inputs = [_kernel_inputs(*c) for c in cases]
    B_local = shapes.pop().field(np.concatenate([i[0] for i in inputs]), np.concatenate([i[1] for i in inputs]),
                                 np.concatenate([i[2] for i in inputs])).reshape(-1, 3)  # one instance: (3,)
    out, start = [], 0
    for sources, _, _, magnet_rot in cases:
        n, k = len(magnet_rot), len(sources)
        block = B_local[start:start + n * k].reshape(n, k, 3)
        start += n * k
        B_magnet = sum(block[:, i] @ Rk.T for i, Rk in enumerate(sources.rotations))  # loop over k sources
        out.append(np.einsum("nij,nj->ni", magnet_rot, B_magnet))  # R B, one pass (elementwise sums are 4x slower)
    return out


def _kernel_inputs(sources: MagnetSources, observers, magnet_pos, magnet_rot):
    """Observers in each source's own frame, dimensions and polarizations, (N k, 3) or (N k, 2) each."""
    n = len(magnet_pos)
    # einsum, not stacked matmul (2x slower) nor elementwise products and a sum (5x slower), for N 3x3 products
    obs_magnet = np.einsum("ni,nij->nj", observers - magnet_pos, magnet_rot)  # R^T (o - p)
    obs_local = np.stack([(obs_magnet - x) @ Rk for x, Rk in zip(sources.positions, sources.rotations)], axis=1)
    return (obs_local.reshape(-1, 3), np.tile(sources.dimensions, (n, 1)), np.tile(sources.polarizations, (n, 1)))


def dipole_field(moment_world: np.ndarray, observers: np.ndarray, dipole_pos: np.ndarray) -> np.ndarray:
    """The point dipole's field, B = mu0 / (4 pi |r|^3) [3 (m . r^) r^ - m], r from the dipole to the observer.

    Parameters
    ----------
    moment_world : ndarray, shape (N, 3)
        Dipole moments (A m^2).
    observers : ndarray, shape (N, 3)
        Observer points (m).
    dipole_pos : ndarray, shape (N, 3)
        Dipole positions (m).

    Returns
    -------
    ndarray, shape (N, 3)
        B at each observer (T).

    Examples
    --------
    >>> import numpy as np
    >>> from twin.field.sources import dipole_field
    >>> B = dipole_field(np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, 0.1]]), np.zeros((1, 3)))
    >>> float(np.round(B[0, 2] * 1e6, 3))  # uT on the axis of 1 A m^2 at 10 cm: mu0 m / (2 pi r^3)
    200.0
    """
    r = observers - dipole_pos
    dist = np.linalg.norm(r, axis=-1, keepdims=True)
    rhat = r / dist
    mr = np.sum(moment_world * rhat, axis=-1, keepdims=True)
    return MU0 / (4 * np.pi * dist**3) * (3 * mr * rhat - moment_world)


def dipole_moment_for_field(B: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Inverse of ``dipole_field`` (seed paper, Eq. dipole inverse): the moment that makes field B at offset r,
    m = (6 pi/mu0)(B.r)|r| r - (4 pi/mu0)|r|^3 B. Even in r."""
    B, r = np.asarray(B, float), np.asarray(r, float)
    dist = np.linalg.norm(r, axis=-1, keepdims=True)
    Br = np.sum(B * r, axis=-1, keepdims=True)
    return (6 * np.pi / MU0) * Br * dist * r - (4 * np.pi / MU0) * dist**3 * B


@dataclass(frozen=True)
class ToolField:
    """The tool's field plus a constant background, for any observers and magnet poses (SI, world frame).

    Attributes
    ----------
    sources : MagnetSources
        The magnet's cylinders or cuboids in the magnet frame.
    background_T : ndarray, shape (3,)
        Constant background field, world frame (T).
    cache : dict
        Derived numbers remembered per field (distances for a given |B|).

    Examples
    --------
    >>> import numpy as np
    >>> from twin.bench.magnet import ToolSpec
    >>> from twin.field.sources import ToolField
    >>> field = ToolField.from_tool(ToolSpec())
    >>> B = field.world([0.1, 0.0, 0.0], np.zeros(3), np.eye(3))  # 10 cm along the magnet's axis
    >>> B.shape, bool(B[0, 0] > 0)
    ((1, 3), True)
    """

    sources: MagnetSources
    background_T: np.ndarray  # world frame
    cache: dict = field(default_factory=dict, compare=False, repr=False)  # derived numbers (twin.field.targets)

    @classmethod
    def from_tool(cls, tool: ToolSpec, background_T=(0.0, 0.0, 0.0)) -> "ToolField":
        return cls(tool_sources(tool), np.asarray(background_T, float))

    @property
    def transverse(self) -> bool:
        """Magnetised across the magnet x axis (the tool axis): the field at the sensor turns with the roll."""
        m = self.sources.moment_vector
        return bool(abs(m[0]) < 0.5 * np.linalg.norm(m))

    def world(self, observers, magnet_pos, magnet_rot, model: FieldModel = "exact") -> np.ndarray:
        """B (T, world frame) at observers (N,3) or (3,) for N magnet poses; broadcast like numpy."""
        magnet_pos = np.atleast_2d(np.asarray(magnet_pos, float))
        magnet_rot = np.asarray(magnet_rot, float).reshape(-1, 3, 3)
        n = max(len(magnet_pos), len(magnet_rot))
        observers = np.broadcast_to(np.asarray(observers, float), (n, 3))
        magnet_pos = np.broadcast_to(magnet_pos, (n, 3))
        magnet_rot = np.broadcast_to(magnet_rot, (n, 3, 3))
        if model == "exact":
            # magpylib's elliptic-integral loop never ends on a NaN: non-finite poses give NaN without calling it
            ok = np.isfinite(observers).all(1) & np.isfinite(magnet_pos).all(1) & np.isfinite(magnet_rot).all((1, 2))
            if ok.all():  # the usual case: no masked copies of the poses
                B = solid_field(self.sources, observers, magnet_pos, magnet_rot)
            else:
                B = np.full((n, 3), np.nan)
                if ok.any():
                    B[ok] = solid_field(self.sources, observers[ok], magnet_pos[ok], magnet_rot[ok])
        elif model == "dipole":
            m_world = np.einsum("nij,j->ni", magnet_rot, self.sources.moment_vector)
            B = dipole_field(m_world, observers, magnet_pos + magnet_rot @ self.sources.centre)
        else:
            raise ValueError(f"field model must be 'exact' or 'dipole', got {model!r}")
        return B + self.background_T

    def in_frame(self, observers, frame_rot, magnet_pos, magnet_rot, model: FieldModel = "exact") -> np.ndarray:
        """B in the observer's own frame (rotation (3,3) or (N,3,3), frame -> world): R^T B_world."""
        Bw = self.world(observers, magnet_pos, magnet_rot, model)
        return np.einsum("...ji,...j->...i", np.asarray(frame_rot, float), Bw)
