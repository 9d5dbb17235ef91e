"""Complete inverse kinematics of the magnet pose: every joint solution that puts the magnet centre at a point
with its axis along a direction (roll free), for one or many targets at once. Derivation: ``docs/ik.md``.

The magnet sits on the joint-6 axis, so its centre and axis depend on q1..q5 only. The Ned2's structure (checked
on the compiled model at construction, ``GeometryError`` otherwise): joints 1 and 2 intersect at the shoulder S,
2 and 3 are parallel and the arm is planar, joints 4 and 5 intersect at the wrist centre W, 5 is perpendicular to
4 and to 6, and joint 6 is offset from W by ``e`` along its axis and ``r`` (9.25 mm) across it. For a target
(centre c, axis a) the joint-6 anchor is P6 = c - L a, and with the joint-5 axis w = cos psi u + sin psi v
(u, v spanning the plane normal to a) the wrist centre is

    W(psi) = P6 - e a - r (w x a) = C + r (cos psi v - sin psi u).

For each psi, W fixes q1..q3 in closed form (front or back, elbow either side: 4 branches) and with them the
joint-4 axis a4; the one remaining condition is f(psi) = w . a4(psi) = 0. Its roots give q4 (turning the joint-5
axis onto w about a4) and q5 (turning a4 onto a about w). Roots are bracketed on a grid of psi where the whole
wrist circle is in the arm's reach, and on the exact arcs where only part of it is (arc ends refined on the reach
margin, samples clustered at the ends where the arm straightens); a pair of roots closer than a grid step is
caught at the extremum of f between them. Each bracket is polished (Illinois) to |f| < 1e-13.

The hot path works on separate x, y, z arrays: numpy's per-call cost, not arithmetic, is what a single target
pays. Frames: targets and results in the world frame; the setup's base pose is taken into account.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from twin.core.errors import MagtwinError
from twin.core.lazy import lazy_module
from twin.kinematics import native_ik
from twin.model.robot import RobotDescription

mujoco = lazy_module("mujoco")

N_PSI = 64  # grid of the 1-D search where the whole wrist circle is in reach
N_ARC = 128  # samples on an arc where only part of it is
EDGE_MARGIN = 1e-4  # m^2: a reach margin this close to 0 on the grid may cross it between two grid points
POLISH_STEPS = 12
F_TOL = 1e-13
STEP_TOL = 1e-9  # rad
MAX_FK_ERROR = 1e-9  # m and rad: what a returned branch may be off by
_TAU = 2 * np.pi
# branch b: bit 0 = back (the arm reaching over the base), bit 1 = elbow on the other side
_FB = np.array([1.0, -1.0, 1.0, -1.0])
_EL = np.array([1.0, 1.0, -1.0, -1.0])
_SIDES = np.array([1.0, -1.0])[:, None]  # fb of branches 0, 1 (and 2, 3) along the branch axis of a grid


class GeometryError(MagtwinError):
    """The model's kinematics are not the structure the closed form assumes."""


def _wrap(x):
    return (x + np.pi) % _TAU - np.pi


@dataclass(frozen=True)
class ArmGeometry:
    """The Ned2's kinematic constants in the base frame, read from the compiled model at q = 0 (m)."""

    shoulder_z: float  # height of the joint 1 / joint 2 intersection
    upper: np.ndarray  # (x, z) of joint 3 from the shoulder, in the arm plane
    forearm: np.ndarray  # (x, z) of the wrist centre from joint 3
    axial: float  # e: joint-6 anchor from the wrist centre along the joint-6 axis
    offset: float  # r: joint-6 axis from the wrist centre, across it
    reach: float  # L: magnet centre from the joint-6 anchor along the axis
    base_rot: np.ndarray  # world <- base
    base_pos: np.ndarray

    @classmethod
    def from_assembly(cls, assembly) -> "ArmGeometry":
        """The constants of the arm as drawn: a calibration's (or a simulated bench's) link offsets are taken off
        first, so that the structure holds (``MagnetIK`` finishes every branch on the real model)."""
        model = assembly.model
        if assembly.setup.arm.body_offsets_m:
            model = copy.copy(model)
            for name, offset in assembly.setup.arm.body_offsets_m:
                model.body_pos[model.body(name).id] -= offset
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        robot = RobotDescription.from_model(model)
        ids = [model.joint(j).id for j in robot.joints]
        base = model.body(robot.bodies[0]).id
        R, t = data.xmat[base].reshape(3, 3).copy(), data.xpos[base].copy()
        anchor = (data.xanchor[ids] - t) @ R  # base frame
        axis = data.xaxis[ids] @ R
        magnet = (data.site_xpos[assembly.magnet_site] - t) @ R
        magnet_x = data.site_xmat[assembly.magnet_site].reshape(3, 3)[:, 0] @ R
        _check_structure(anchor, axis, magnet, magnet_x)
        e = float((anchor[5] - anchor[4]) @ axis[5])
        r = float(np.linalg.norm(anchor[5] - anchor[4] - e * axis[5]))
        return cls(float(anchor[1][2]), (anchor[2] - anchor[1])[[0, 2]], (anchor[4] - anchor[2])[[0, 2]], e, r,
                   float((magnet - anchor[5]) @ axis[5]), R, t)


def _distance_of_lines(p1, d1, p2, d2) -> float:
    n = np.cross(d1, d2)
    if np.linalg.norm(n) < 1e-9:
        return float(np.linalg.norm(np.cross(p2 - p1, d1)))
    return float(abs((p2 - p1) @ n) / np.linalg.norm(n))


def _check_structure(anchor, axis, magnet, magnet_x) -> None:
    v = anchor[5] - anchor[4]
    perp = v - (v @ axis[5]) * axis[5]
    checks = {
        "joints 1 and 2 intersect": _distance_of_lines(anchor[0], axis[0], anchor[1], axis[1]) < 1e-9,
        "joint 1 is vertical through the base origin": np.allclose(axis[0], [0, 0, 1]) and np.allclose(anchor[0][:2], 0),
        "joints 2 and 3 are parallel, normal to the arm plane": np.allclose(axis[1], [0, -1, 0])
        and np.allclose(axis[2], [0, -1, 0]),
        "the arm is planar": abs(anchor[2][1]) < 1e-12 and abs(anchor[4][1]) < 1e-12,
        "joints 4 and 5 intersect": _distance_of_lines(anchor[3], axis[3], anchor[4], axis[4]) < 1e-9,
        "joint 4 is along x at q = 0": np.allclose(axis[3], [1, 0, 0]),
        "joint 5 is normal to 4 and 6": abs(axis[4] @ axis[3]) < 1e-12 and abs(axis[4] @ axis[5]) < 1e-12,
        "joint 6 is along joint 4 at q = 0": np.allclose(axis[5], axis[3]),
        "the magnet sits on the joint-6 axis": np.linalg.norm(np.cross(magnet - anchor[5], axis[5])) < 1e-12
        and np.allclose(magnet_x, axis[5]),
        "joint 6 is offset from the wrist along w x a": np.linalg.norm(perp) > 0
        and np.allclose(perp / np.linalg.norm(perp), np.cross(axis[4], axis[5]), atol=1e-9),
    }
    failed = [k for k, ok in checks.items() if not ok]
    if failed:
        raise GeometryError(f"the arm model does not have the structure of the closed-form IK: not {failed[0]}")


class _Circles:
    """Wrist circles of N targets as stacked components (3, N, ...): centre C, axis a, basis u, v, and the
    wrist centre's cos and sin coefficients r v and -r u (one array per vector: numpy's per-call cost, not
    arithmetic, is what a single target pays)."""

    __slots__ = ("C", "a", "u", "v", "Wc", "Ws")

    def __init__(self, C, a, u, v, Wc, Ws):
        self.C, self.a, self.u, self.v, self.Wc, self.Ws = C, a, u, v, Wc, Ws

    def _map(self, fn) -> "_Circles":
        return _Circles(*(fn(x) for x in (self.C, self.a, self.u, self.v, self.Wc, self.Ws)))

    def take(self, index) -> "_Circles":
        return self._map(lambda x: x[:, index])

    def expand(self, *axes) -> "_Circles":
        """Each component with new trailing axes, to broadcast against samples."""
        shape = (slice(None), slice(None)) + (None,) * len(axes)
        return self._map(lambda x: x[shape])


class MagnetIK:
    """Every joint solution that puts the magnet's centre at a point with its axis along a direction (roll free), for
    one target or thousands at once (``docs/ik.md``).

    Parameters
    ----------
    assembly : Assembly
        The compiled model; its structure is checked (``GeometryError`` otherwise) and its joint zeros and link
        offsets (a calibration's) are honoured.
    n_psi : int
        Grid of the 1-D search along the wrist circle.
    engine : {"auto", "python"}
        "auto": the 1-D search on the compiled kernel (``twin.kinematics.native_ik``) where it is built, else on
        numpy; "python": always on numpy (the reference the kernel is tested against).

    Attributes
    ----------
    g : ArmGeometry
        The arm's kinematic constants, as drawn.
    q_zero : ndarray, shape (6,)
        The joints' zero errors the model carries (rad).
    """

    def __init__(self, assembly, n_psi: int = N_PSI, engine: str = "auto"):
        self.g = g = ArmGeometry.from_assembly(assembly)
        # the joints' zero errors (``twin.bench.setup.ArmCorrection``): the closed form works in turned angles, the arm
        # in its own (turned = own + zero; qpos0 = -zero), and the geometry is read at qpos0
        self.q_zero = -assembly.model.qpos0[assembly.joint_qpos]
        # link offsets break the structure slightly: branches are solved as drawn and finished on the real model
        self._exact = _ExactForward(assembly) if assembly.setup.arm.body_offsets_m else None
        self._L2, self._L3 = float(np.hypot(*g.upper)), float(np.hypot(*g.forearm))
        self._b2, self._b3 = float(np.arctan2(g.upper[1], g.upper[0])), float(np.arctan2(g.forearm[1], g.forearm[0]))
        self._c3, self._s3 = float(np.cos(self._b3)), float(np.sin(self._b3))
        self._k = self._L2**2 - self._L3**2
        self._L2sq = self._L2**2
        self._c3L, self._s3L = self._c3 / self._L3, self._s3 / self._L3
        self.n_psi = n_psi
        if engine not in ("auto", "python"):
            raise ValueError(f"engine {engine!r}: 'auto' (the compiled kernel where it is built) or 'python'")
        self.engine = engine
        self._psi = np.linspace(0.0, _TAU, n_psi, endpoint=False)
        self._cos, self._sin = np.cos(self._psi), np.sin(self._psi)

    # --- geometry along the wrist circle ------------------------------------------------------------------
    def _circles(self, centres, axes) -> _Circles:
        g = self.g
        a = (axes @ g.base_rot).T
        c = ((centres - g.base_pos) @ g.base_rot).T
        vertical = np.abs(a[2]) >= 0.9  # u = ref x a with ref = z, or x for a near-vertical axis
        u = np.stack([np.where(vertical, 0.0, -a[1]), np.where(vertical, -a[2], a[0]), np.where(vertical, a[1], 0.0)])
        u = u / np.sqrt(np.sum(u * u, axis=0))
        v = np.stack(_cross(a, u))
        return _Circles(c - (g.reach + g.axial) * a, a, u, v, g.offset * v, -g.offset * u)

    def _state(self, cos, sin, k: _Circles):
        """Joint-5 axis w and wrist centre W (stacked (3, ...)) at angles given by cos, sin, and the reach
        margin."""
        w = cos * k.u + sin * k.v
        W = k.C + cos * k.Wc + sin * k.Ws
        rho = np.hypot(W[0], W[1])
        z = W[2] - self.g.shoulder_z
        D2 = rho * rho + z * z
        Dn = np.sqrt(D2)
        along = (self._k + D2) / (2 * Dn)
        return w, W, rho, z, Dn, along, self._L2sq - along * along

    def _margin(self, psi, k: _Circles):
        return self._state(np.cos(psi), np.sin(psi), k)[-1]

    def _arm(self, state, fb, el):
        """f = w . a4 and the arm plane's pieces for branches (fb, el) broadcast against the state."""
        w, W, rho, z, Dn, along, m = state
        x = fb * rho
        across = el * np.sqrt(np.maximum(m, 0.0))
        inv = 1.0 / Dn
        ex, ez = (along * x - across * z) * inv, (along * z + across * x) * inv  # the elbow, from the shoulder
        Vx, Vz = x - ex, z - ez  # the forearm, in the arm plane
        Ah = self._c3L * Vx + self._s3L * Vz  # the joint-4 axis: horizontal and vertical parts
        Az = self._c3L * Vz - self._s3L * Vx
        wh = fb * (w[0] * W[0] + w[1] * W[1]) / rho  # w along the arm plane's horizontal direction
        return Ah * wh + Az * w[2], (ex, ez, Vx, Vz, Ah, Az)

    def _halves(self, state, fb):
        """f = g0 + el g1 for arm side fb: the elbow side el only flips the sign of g1, so a grid computes the
        four branches from two (the same f as ``_arm``, rearranged; ``docs/ik.md`` section 3)."""
        w, W, rho, z, Dn, along, m = state
        inv = 1.0 / Dn
        t = 1.0 - along * inv
        Pr = (w[0] * W[0] + w[1] * W[1]) / rho
        alpha = fb * (self._c3L * Pr) - self._s3L * w[2]
        beta = fb * (self._s3L * Pr) + self._c3L * w[2]
        fb_rho = fb * rho
        g0 = t * (alpha * fb_rho + beta * z)
        g1 = (alpha * z - beta * fb_rho) * (np.sqrt(np.maximum(m, 0.0)) * inv)
        return g0, g1

    def _f(self, psi, branch, k: _Circles):
        g0, g1 = self._halves(self._state(np.cos(psi), np.sin(psi), k), _FB[branch])
        return g0 + _EL[branch] * g1

    def _f_branches(self, state):
        """f of the four branches (..., 4, n) from a state sampled as (..., 1, n)."""
        g0, g1 = self._halves(state, _SIDES)
        return np.concatenate([g0 + g1, g0 - g1], axis=-2)

    # --- solving --------------------------------------------------------------------------------------------
    def solve(self, centres, axes) -> "Branches":
        """Every branch for N targets: centres (N, 3) in m and axes (N, 3) (normalised here), world frame."""
        c = np.atleast_2d(np.asarray(centres, float))
        a = np.atleast_2d(np.asarray(axes, float))
        target, branch, q, residual = self._roots(c, a / np.linalg.norm(a, axis=1, keepdims=True))
        ok = residual < 1e-11
        loose = np.flatnonzero(~ok & (residual < 1e-6))  # at an arc end, where f is steepest: finish in q
        if len(loose):
            q[loose] = self._gauss_newton(q[loose], c[target[loose]], a[target[loose]])
            ok[loose] = self._fk_error(q[loose], c[target[loose]], a[target[loose]]) < MAX_FK_ERROR
        q = q[ok] if not self.q_zero.any() else _wrap(q[ok] - self.q_zero)
        target, branch = target[ok], branch[ok]
        if self._exact is not None and len(q):
            q = self._exact.refine(q, c[target], a[target] / np.linalg.norm(a[target], axis=1, keepdims=True))
            good = self._exact.error(q, c[target], a[target]) < MAX_FK_ERROR
            q, target, branch = q[good], target[good], branch[good]
        return Branches(len(c), target, branch, q)

    def _roots(self, c, a):
        """(target, branch, q, residual) of every bracket's polished root, on the compiled kernel where it is
        built (``twin.kinematics.native_ik``), else on numpy; a target the kernel leaves over goes to numpy."""
        if self.engine == "python" or self.n_psi > native_ik.MAX_PSI or native_ik.kernel() is None:
            return self._roots_numpy(c, a)
        g = self.g
        target, branch, q, residual = native_ik.roots(self.native_constants, self.n_psi, (c - g.base_pos) @ g.base_rot,
                                                      a @ g.base_rot)
        left = np.unique(target[branch < 0])
        if len(left) == 0:
            return target, branch, q, residual
        keep = branch >= 0
        t2, b2, q2, r2 = self._roots_numpy(c[left], a[left])
        return (np.concatenate([target[keep], left[t2]]), np.concatenate([branch[keep], b2]),
                np.concatenate([q[keep], q2]), np.concatenate([residual[keep], r2]))

    def _roots_numpy(self, c, a):
        k = self._circles(c, a)
        target, branch, lo, hi, f_lo, f_hi = self._brackets(k)
        kt = k.take(target)
        psi = self._polish(lo, hi, f_lo, f_hi, branch, kt)
        q, residual = self._joints(psi, branch, kt)
        return target, branch, q, residual

    @property
    def native_constants(self) -> np.ndarray:
        """The kernel's constants, in the order of the C file's ``Arm``."""
        g = self.g
        return np.array([g.shoulder_z, self._k, self._L2sq, self._c3L, self._s3L, self._b2, self._b3,
                         g.reach + g.axial, g.offset])

    def _fk_error(self, q, c, a) -> np.ndarray:
        pos, axis = self._turned_forward(q)
        a = a / np.linalg.norm(a, axis=1, keepdims=True)
        return np.maximum(np.linalg.norm(pos - c, axis=1), np.linalg.norm(axis - a, axis=1))

    def _gauss_newton(self, q, c, a, steps: int = 3):
        """A few Gauss-Newton steps on q1..q5 (centre and axis residuals, numerical Jacobian), for the rare
        solutions the 1-D polish leaves slightly off (a root at an arc end, where f is steepest)."""
        a = a / np.linalg.norm(a, axis=1, keepdims=True)

        def residual(qq):
            pos, axis = self._turned_forward(qq)
            return np.concatenate([pos - c, axis - a], axis=1)

        q = q.copy()
        for _ in range(steps):
            r0 = residual(q)
            J = np.stack([(residual(q + np.eye(6)[j] * 1e-7) - r0) / 1e-7 for j in range(5)], axis=2)
            for i in range(len(q)):  # a handful of solutions at most
                q[i, :5] += np.linalg.lstsq(J[i], -r0[i], rcond=None)[0]
        return _wrap(q)

    def _brackets(self, k: _Circles):
        """(target, branch, lo, hi, f_lo, f_hi) of every bracket [lo, hi] holding one root of f: on the grid
        where the whole wrist circle is safely in reach, on the exact arcs elsewhere."""
        K = self.n_psi
        state = self._state(self._cos, self._sin, k.expand(1, 2))  # (N, 1, K)
        f = self._f_branches(state)  # (N, 4, K)
        m = state[-1][:, 0]
        whole = (m > 0).all(axis=1)
        near = np.flatnonzero(whole & (m.min(axis=1) < EDGE_MARGIN))  # may dip out of reach between samples
        if len(near):
            whole[near[self._margin(self._vertex(m[near], peak=False), k.take(near)) <= 0]] = False
        w = np.flatnonzero(whole)
        psi = np.broadcast_to(np.concatenate([self._psi, self._psi[:2] + _TAU]), (len(w), 4, K + 2))
        out = self._sampled_brackets(psi, np.concatenate([f[w], f[w, :, :2]], axis=2), w, k, cyclic=True)
        edge = np.flatnonzero(~whole & (m.max(axis=1) > -EDGE_MARGIN))
        arcs = self._arcs(m[edge], k.take(edge)) if len(edge) else None
        if arcs is not None:
            t, start, span = arcs
            psi = np.broadcast_to((start[:, None] + span[:, None] * _end_clustered(N_ARC))[:, None, :],
                                  (len(t), 4, N_ARC))
            arc = psi[:, :1, :]
            f = self._f_branches(self._state(np.cos(arc), np.sin(arc), k.take(edge[t]).expand(1, 2)))
            out = [np.concatenate(p) for p in zip(out, self._sampled_brackets(psi, f, edge[t], k, cyclic=False))]
        return out

    def _sampled_brackets(self, psi, f, target, k: _Circles, cyclic: bool):
        """Brackets from samples psi, f (M, 4, n) of circles ``target`` (M,): every sign change, and two either
        side of an extremum of f that crosses zero between samples (two roots within one step). A cyclic set
        repeats its first two samples at the end (sign changes are taken up to the first repeat only)."""
        last = f.shape[2] - (2 if cyclic else 1)
        m_, b, i = np.nonzero(np.sign(f[..., :last]) != np.sign(f[..., 1:last + 1]))
        out = [target[m_], b, psi[m_, b, i], psi[m_, b, i + 1], f[m_, b, i], f[m_, b, i + 1]]
        fm, f0, fp = f[..., :-2], f[..., 1:-1], f[..., 2:]
        near = (np.abs(f0) <= np.maximum(np.abs(fm - f0), np.abs(fp - f0))) & (np.sign(fm) == np.sign(f0)) \
            & (np.sign(fp) == np.sign(f0)) & ((f0 - fm) * (fp - f0) < 0)
        m_, b, i = np.nonzero(near)
        if len(m_) == 0:
            return out
        kt = k.take(target[m_])
        lo, hi, f_mid = psi[m_, b, i], psi[m_, b, i + 2], f[m_, b, i + 1]
        ext = self._extremum(lo, psi[m_, b, i + 1], hi, f_mid, b, kt)
        f_ext = self._f(ext, b, kt)
        c = np.sign(f_ext) != np.sign(f_mid)
        t, b, lo, ext, hi, f_ext = target[m_][c], b[c], lo[c], ext[c], hi[c], f_ext[c]
        f_lo, f_hi = f[m_[c], b, i[c]], f[m_[c], b, i[c] + 2]
        extra = [np.concatenate([t, t]), np.concatenate([b, b]), np.concatenate([lo, ext]), np.concatenate([ext, hi]),
                 np.concatenate([f_lo, f_ext]), np.concatenate([f_ext, f_hi])]
        return [np.concatenate([o, e]) for o, e in zip(out, extra)]

    def _extremum(self, lo, mid, hi, f_mid, branch, k: _Circles, steps: int = 14):
        """The extremum of f between lo and hi that faces zero (the maximum of a negative dip, the minimum of a
        positive one), by golden-section search (robust where a parabola through the samples points the wrong
        way); returns a point where f has changed sign when there is one."""
        sense = -np.sign(f_mid)  # maximise sense * f
        golden = 0.3819660112501051
        best_x, best_y = mid, sense * f_mid
        for _ in range(steps):
            x1, x2 = lo + golden * (hi - lo), hi - golden * (hi - lo)
            y1, y2 = sense * self._f(x1, branch, k), sense * self._f(x2, branch, k)
            right = y2 > y1
            lo, hi = np.where(right, x1, lo), np.where(right, hi, x2)
            x, y = np.where(right, x2, x1), np.maximum(y1, y2)
            better = y > best_y
            best_x, best_y = np.where(better, x, best_x), np.where(better, y, best_y)
            if np.all(best_y > 0):
                break
        return best_x

    def _arcs(self, m, k: _Circles):
        """The arcs of P wrist circles that are inside the reach near its edge: (circle, start, span). The ends
        are bracketed by the margin's sign changes on the grid, or, where it crosses zero between two grid points
        (a circle grazing the reach from inside or outside), either side of the parabola's vertex."""
        P, K = m.shape
        step = _TAU / K
        up_t, up_i = np.nonzero((m <= 0) & (np.roll(m, -1, axis=1) > 0))
        dn_t, dn_i = np.nonzero((m > 0) & (np.roll(m, -1, axis=1) <= 0))
        ups = [up_t, self._psi[up_i], self._psi[up_i] + step]
        dns = [dn_t, self._psi[dn_i], self._psi[dn_i] + step]
        for peak, lists in ((True, (ups, dns)), (False, (dns, ups))):  # grazing from outside, dipping from inside
            c = np.flatnonzero(~(m > 0).any(axis=1) if peak else (m > 0).all(axis=1))
            if len(c) == 0:
                continue
            vertex = self._vertex(m[c], peak)
            v_margin = self._margin(vertex, k.take(c))
            c, vertex = c[(v_margin > 0) == peak], vertex[(v_margin > 0) == peak]
            first, second = lists
            for lst, lo, hi in ((first, vertex - step, vertex), (second, vertex, vertex + step)):
                lst[0], lst[1], lst[2] = (np.concatenate([lst[0], c]), np.concatenate([lst[1], lo]),
                                          np.concatenate([lst[2], hi]))
        if len(ups[0]) == 0:
            return None
        start = self._margin_root(ups[1], ups[2], k.take(ups[0]), rising=True)
        end = self._margin_root(dns[1], dns[2], k.take(dns[0]), rising=False)
        return ups[0], start, _next_end(ups[0], start, dns[0], end)

    def _vertex(self, m, peak: bool):
        """The angle of the parabola's vertex through the grid's best sample and its neighbours."""
        K = m.shape[1]
        best = np.argmax(m, axis=1) if peak else np.argmin(m, axis=1)
        y0, y1, y2 = (m[np.arange(len(m)), (best + d) % K] for d in (-1, 0, 1))
        curv = y0 + y2 - 2 * y1
        x = np.where(curv != 0, 0.5 * (y0 - y2) / np.where(curv != 0, curv, 1), 0.0)
        return self._psi[best] + np.clip(x, -1, 1) * (_TAU / K)

    def _margin_root(self, lo, hi, k: _Circles, rising: bool):
        """Arc ends: roots of the reach margin in [lo, hi] (Illinois, to 1e-14), on the side the arm reaches."""
        f_lo, f_hi = self._margin(lo, k), self._margin(hi, k)
        root = _illinois(lambda x: self._margin(x, k), lo, hi, f_lo, f_hi, 30, 1e-16)
        step = 1e-13 if rising else -1e-13
        for _ in range(3):  # make sure the end is inside the reach (m >= 0 there)
            root = np.where(self._margin(root, k) >= 0, root, root + step)
        return root

    def _polish(self, lo, hi, f_lo, f_hi, branch, k: _Circles):
        """Newton steps (the derivative by a forward difference evaluated in the same call) from the bracket's
        linear interpolation, kept inside the bracket. A step below STEP_TOL leaves an error of its square (an
        error e becomes ~e^2 with f''/f' ~ 1 here), so that last step is taken without evaluating f again."""
        x = np.where(f_hi != f_lo, lo - f_lo * (hi - lo) / np.where(f_hi != f_lo, f_hi - f_lo, 1), 0.5 * (lo + hi))
        h = 1e-7
        n = len(lo)
        kk = k.take(np.concatenate([np.arange(n), np.arange(n)]))
        bb = np.concatenate([branch, branch])
        done = np.zeros(n, bool)
        for _ in range(POLISH_STEPS):
            both = self._f(np.concatenate([x, x + h]), bb, kk)
            y, slope = both[:n], (both[n:] - both[:n]) / h
            right = np.sign(y) == np.sign(f_lo)  # the root lies between x and hi
            lo, f_lo, hi = np.where(right, x, lo), np.where(right, y, f_lo), np.where(right, hi, x)
            step = np.where(slope != 0, y / np.where(slope != 0, slope, 1), 0.0)
            x_new = x - step
            inside = (x_new >= np.minimum(lo, hi)) & (x_new <= np.maximum(lo, hi))
            x = np.where(done, x, np.where(inside, x_new, 0.5 * (lo + hi)))
            done |= (np.abs(step) < STEP_TOL) & inside | (np.abs(y) < F_TOL)
            if done.all():
                break
        return x

    def _joints(self, psi, branch, k: _Circles):
        state = self._state(np.cos(psi), np.sin(psi), k)
        fb = _FB[branch]
        f, (ex, ez, Vx, Vz, Ah, Az) = self._arm(state, fb, _EL[branch])
        w, W, rho, m = state[0], state[1], state[2], state[-1]
        hx, hy = fb * W[0] / rho, fb * W[1] / rho  # the arm plane's horizontal direction
        q1 = np.arctan2(hy, hx)
        q2 = np.arctan2(ez, ex) - self._b2
        q3 = np.arctan2(Vz, Vx) - self._b3 - q2
        a4 = (Ah * hx, Ah * hy, Az)
        w0 = (np.sin(q1), -np.cos(q1), 0.0)  # joint-5 axis at q4 = 0
        q4 = np.arctan2(_dot(_cross(w0, w), a4), _dot(w0, w))
        q5 = np.arctan2(_dot(_cross(a4, k.a), w), _dot(a4, k.a))
        q = _wrap(np.stack([q1, q2, q3, q4, q5, np.zeros_like(q1)], axis=-1))
        residual = np.where((m >= 0) & np.all(np.isfinite(q), axis=1), np.abs(f), np.inf)
        return q, residual

    def forward(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Magnet centre and axis (world) for configurations (N, 6), from the same constants: the closed form's
        own forward map (the tests compare it with MuJoCo's)."""
        return self._turned_forward(np.atleast_2d(q) + self.q_zero)

    def _turned_forward(self, q) -> tuple[np.ndarray, np.ndarray]:
        """``forward`` in the closed form's own angles (the arm's plus its joint zero errors)."""
        g = self.g
        q = np.atleast_2d(q)
        q1, s = q[:, 0], q[:, 1] + q[:, 2]
        h = np.stack([np.cos(q1), np.sin(q1)], axis=-1)

        def lift(xz):
            return np.column_stack([xz[:, 0] * h[:, 0], xz[:, 0] * h[:, 1], xz[:, 1]])

        W = np.array([0.0, 0.0, g.shoulder_z]) + lift(_planar(q[:, 1]) @ g.upper + _planar(s) @ g.forearm)
        a4 = lift(_planar(s) @ np.array([1.0, 0.0]))
        w = _rotate(a4, q[:, 3], np.stack([np.sin(q1), -np.cos(q1), np.zeros_like(q1)], axis=-1))
        a = _rotate(w, q[:, 4], a4)
        centre = W + (g.axial + g.reach) * a + g.offset * np.cross(w, a)
        return centre @ g.base_rot.T + g.base_pos, a @ g.base_rot.T


class _ExactForward:
    """The magnet centre and axis from MuJoCo's own kinematics of the real (calibrated) model, and Newton steps
    on q1..q5 that bring a branch solved on the drawn structure onto it (the magnet stays on the joint-6
    axis, so q6 does not enter). Jacobians from ``mj_jacSite``: the axis a turns as da = w x a dq."""

    STEPS = 4

    def __init__(self, assembly):
        self.model, self.site, self.qpos = assembly.model, assembly.magnet_site, assembly.joint_qpos
        self.dof = assembly.joint_dof
        self.data = mujoco.MjData(self.model)

    def _pose(self, q):
        self.data.qpos[self.qpos] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.site].copy(), self.data.site_xmat[self.site].reshape(3, 3)[:, 0].copy()

    def error(self, Q, c, a) -> np.ndarray:
        a = a / np.linalg.norm(a, axis=1, keepdims=True)
        out = np.empty(len(Q))
        for i, q in enumerate(Q):
            p, x = self._pose(q)
            out[i] = max(np.linalg.norm(p - c[i]), np.linalg.norm(x - a[i]))
        return out

    def refine(self, Q, c, a) -> np.ndarray:
        Q = np.array(Q, float)
        jp, jr = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))
        for i in range(len(Q)):
            for _ in range(self.STEPS):
                p, x = self._pose(Q[i])
                r = np.concatenate([p - c[i], x - a[i]])
                if np.max(np.abs(r)) < 1e-13:
                    break
                mujoco.mj_comPos(self.model, self.data)
                mujoco.mj_jacSite(self.model, self.data, jp, jr, self.site)
                J = np.vstack([jp[:, self.dof[:5]], np.cross(jr[:, self.dof[:5]].T, x).T])
                Q[i, :5] -= np.linalg.lstsq(J, r, rcond=None)[0]
        return _wrap(Q)


def _illinois(fn, lo, hi, f_lo, f_hi, steps: int, tol: float):
    """Illinois false position on brackets [lo, hi] (f_lo, f_hi of opposite signs), vectorised: superlinear,
    and the root stays bracketed. Stops when every |f| < tol."""
    side = np.zeros(len(lo))
    x = lo
    for _ in range(steps):
        denom = f_hi - f_lo
        x = np.where(denom != 0, hi - f_hi * (hi - lo) / np.where(denom != 0, denom, 1), 0.5 * (lo + hi))
        x = np.where((x >= np.minimum(lo, hi)) & (x <= np.maximum(lo, hi)), x, 0.5 * (lo + hi))
        fx = fn(x)
        if np.all(np.abs(fx) < tol):
            break
        left = np.sign(fx) == np.sign(f_lo)  # the root lies between x and hi
        f_hi = np.where(left & (side == 1), 0.5 * f_hi, f_hi)  # hi kept twice: halve its weight
        f_lo = np.where(~left & (side == -1), 0.5 * f_lo, f_lo)
        lo, f_lo = np.where(left, x, lo), np.where(left, fx, f_lo)
        hi, f_hi = np.where(left, hi, x), np.where(left, f_hi, fx)
        side = np.where(left, 1, -1)
    return x


def _end_clustered(n: int) -> np.ndarray:
    """n points on [0, 1], densest at the ends: near an arc end f varies as the square root of the distance
    from it (the arm straightens), and a twice-applied cosine map makes the samples even in that square root's
    square root, so features there are resolved too."""
    s = 0.5 * (1 - np.cos(np.pi * np.linspace(0, 1, n)))
    return 0.5 * (1 - np.cos(np.pi * s))


def _next_end(up_t, start, dn_t, end):
    """Span from each arc start to the first arc end after it (cyclically) on the same circle."""
    span = np.zeros(len(start))
    for j in range(len(start)):  # a circle has one or two arcs: a handful of starts in all
        ends = end[dn_t == up_t[j]]
        if len(ends):
            span[j] = np.min((ends - start[j]) % _TAU)
    return span


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _rotate(axis, angle, v):
    """Rodrigues: v rotated by angle about the unit axis (arrays (N, 3))."""
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    return v * c + np.cross(axis, v) * s + axis * (np.sum(axis * v, axis=-1, keepdims=True)) * (1 - c)


def _planar(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


@dataclass
class Branches:
    """Solutions for N targets: ``target`` (M,) says which target each of the M configurations ``q`` (M, 6)
    belongs to (q6 = 0: the roll is free), ``branch`` (M,) which arm branch (bit 0 back, bit 1 elbow)."""

    n_targets: int
    target: np.ndarray
    branch: np.ndarray
    q: np.ndarray

    def of(self, k: int) -> np.ndarray:
        """The branches (M_k, 6) of target k."""
        return self.q[self.target == k]

    def in_range(self, joint_range) -> np.ndarray:
        lo, hi = np.asarray(joint_range, float).T
        return np.all((self.q >= lo) & (self.q <= hi), axis=1)
