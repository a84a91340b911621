"""A rod problem as numbers: its values as one vector, and the functions of that vector the
shooting needs (the parameters of every section, the state at s = 0 from the start's unknowns,
the six conditions at s = 1), all written so that they take complex values too (derivatives by
the complex step: ``valrod.kernels.rod3d``).

Non-dimensional as ``Scales`` says: lengths by its length, forces by bending / length^2,
moments by bending / length. s in [0, 1] is the fraction of the rod's length.

The start's six unknowns: a clamp or sleeve: n(0), m(0); a pin: n(0) and the rotation vector
theta of its frame from the reference frame; a free end: r(0) and theta. A free end's moment
and a pin's zero moment are given in space; m is in the body frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from valrod.rod.model import Clamp, Free, Pin, RodProblem, Scales

N_STATE = 13
N_START = 6
NP = 10


def norm(v: np.ndarray) -> np.ndarray:
    """Euclidean norm that keeps a complex step (no absolute value)."""
    return np.sqrt(np.sum(v * v))


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """p (x) q, scalar first (any dtype; leading axes broadcast)."""
    a0, a1, a2, a3 = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    b0, b1, b2, b3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack((a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                     a0 * b1 + b0 * a1 + a2 * b3 - a3 * b2,
                     a0 * b2 + b0 * a2 + a3 * b1 - a1 * b3,
                     a0 * b3 + b0 * a3 + a1 * b2 - a2 * b1), axis=-1)


def conj(q: np.ndarray) -> np.ndarray:
    return np.concatenate((q[..., :1], -q[..., 1:]), axis=-1)


def rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix body -> space of q / |q| (any dtype; q (..., 4) gives (..., 3, 3))."""
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    n2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    rows = [
        [q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
        [2 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 - q0 * q1)],
        [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3],
    ]
    R = np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)
    return R / n2[..., None, None]


def quaternion_of(R: np.ndarray) -> np.ndarray:
    """The unit quaternion of a rotation matrix (real), scalar part >= 0."""
    tr = np.trace(R)
    if tr > 0:
        w = math.sqrt(1.0 + tr) / 2
        q = np.array([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
                      (R[1, 0] - R[0, 1]) / (4 * w)])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        t = math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k]) / 2
        q = np.zeros(4)
        q[0] = (R[k, j] - R[j, k]) / (4 * t)
        q[1 + i] = t
        q[1 + j] = (R[j, i] + R[i, j]) / (4 * t)
        q[1 + k] = (R[k, i] + R[i, k]) / (4 * t)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def exp_quat(theta: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation vector theta (any dtype; exact near zero)."""
    a2 = (theta @ theta) / 4.0  # (half angle)^2
    if abs(a2) < 1e-6:
        c = 1 - a2 / 2 + a2 * a2 / 24 - a2**3 / 720
        sinc = 1 - a2 / 6 + a2 * a2 / 120 - a2**3 / 5040
    else:
        a = np.sqrt(a2)
        c, sinc = np.cos(a), np.sin(a) / a
    return np.concatenate(([c], 0.5 * sinc * theta))


@dataclass(frozen=True)
class Layout:
    """Where each key's number sits in the value vector, and the problem's structure."""

    problem: RodProblem
    scales: Scales
    keys: tuple[str, ...]
    memo: dict[tuple[str, bytes], np.ndarray] = field(default_factory=dict, compare=False, repr=False)
    memo_index: dict[str, list[int]] = field(default_factory=dict, compare=False, repr=False)
    positions: dict[str, int] = field(default_factory=dict, compare=False, repr=False)  # key -> index

    @classmethod
    def of(cls, problem: RodProblem, scales: Scales | None = None) -> Layout:
        return cls(problem, scales or problem.scales(), tuple(problem.values()))

    def index(self, key: str) -> int:
        if not self.positions:
            self.positions.update({k: i for i, k in enumerate(self.keys)})
        try:
            return self.positions[key]
        except KeyError:
            raise KeyError(f"no number {key!r} in the problem; its keys are {', '.join(self.keys)}") from None

    def vector(self, problem: RodProblem | None = None) -> np.ndarray:
        vals = (problem or self.problem).values()
        return np.array([vals[k] for k in self.keys])

    def get(self, v: np.ndarray, key: str, n: int = 0) -> np.ndarray:
        """The number at key (n = 0) or the n-vector key[0..n-1]."""
        if n == 0:
            return v[self.index(key)]
        i = self.index(f"{key}[0]")
        return v[i: i + n]

    def breaks(self) -> np.ndarray:
        """s at the ends of the sections (0, ..., 1)."""
        shares = [p.share for p in self.problem.rod.pieces()]
        return np.concatenate(([0.0], np.cumsum(shares) / sum(shares)))

    def section_params(self, v: np.ndarray) -> list[np.ndarray]:
        """The kernel parameters (NP,) of every section (non-dimensional)."""
        L, B = self.scales.length, self.scales.bending
        ell = self.get(v, "rod.length") / L
        w = self.get(v, "rod.weight")
        d = self.get(v, "rod.weight_direction", 3)
        f = w * d / norm(d) * L**3 / B
        sections = self.problem.rod.sections
        out = []
        for i in range(max(1, len(sections))):
            pre = f"rod.sections[{i}]." if sections else "rod."
            bend = self.get(v, pre + "bending", 2) / B
            C = self.get(v, pre + "torsion") / B
            u0 = self.get(v, pre + "curvature", 3) * L
            out.append(np.concatenate(([ell, C], bend, u0, f)))
        return out

    def end_quaternion(self, v: np.ndarray, which: str) -> np.ndarray:
        """The quaternion of the rotation a clamp or sleeve imposes: that of its untwisted frame
        times the twist's (cos phi/2, sin phi/2, 0, 0), so that it runs on continuously with phi
        (a 4 pi period, as the sleeve's). Memoised by the end's own values; complex-stepped too."""
        key = (which, np.asarray(v)[self.frame_index(which)].tobytes())
        if key not in self.memo:
            if len(self.memo) > 64:
                self.memo.clear()
            end = getattr(self.problem, which)
            normal = None if end.normal is None else self.get(v, f"{which}.normal", 3)
            q0 = quaternion_of_any(clamp_frame(self.get(v, f"{which}.tangent", 3), normal, 0.0))
            phi = self.get(v, f"{which}.twist")
            twist = np.array([np.cos(phi / 2), np.sin(phi / 2), 0.0 * phi, 0.0 * phi])
            self.memo[key] = quat_mul(q0, twist)
        return self.memo[key]

    def frame_index(self, which: str) -> list[int]:
        """Where a clamp's or sleeve's orientation sits in v: tangent, twist, normal (if given)."""
        if which not in self.memo_index:
            end = getattr(self.problem, which)
            names = [f"tangent[{i}]" for i in range(3)] + ["twist"]
            if end.normal is not None:
                names += [f"normal[{i}]" for i in range(3)]
            self.memo_index[which] = [self.index(f"{which}.{name}") for name in names]
        return self.memo_index[which]

    def reference_frame(self, which: str) -> np.ndarray:
        """The frame a pin or free end's rotation vector is measured from: the other end's
        clamp frame, or d1 along the span (e_x if there is none)."""
        p = self.problem
        other = p.end if which == "start" else p.start
        if isinstance(other, Clamp):
            normal = None if other.normal is None else np.array(other.normal)
            return clamp_frame(np.array(other.tangent), normal, other.twist)
        a = getattr(p.start, "position", None)
        b = getattr(p.end, "position", None)
        t = np.array([1.0, 0.0, 0.0])
        if a is not None and b is not None and np.linalg.norm(np.subtract(b, a)) > 0:
            t = np.subtract(b, a) / np.linalg.norm(np.subtract(b, a))
        return clamp_frame(t, None, 0.0)

    def start_state(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The state at s = 0 from the start's six unknowns x and the values v."""
        st = self.problem.start
        Fs, Ms, L = self.scales.force, self.scales.moment, self.scales.length
        dtype = np.result_type(x, v)
        y = np.zeros(N_STATE, dtype=dtype)
        if isinstance(st, Clamp):
            y[0:6] = x[0:6]
            y[6:10] = self.end_quaternion(v, "start")
            y[10:13] = self.get(v, "start.position", 3) / L
            return y
        q = quat_mul(quaternion_of(self.reference_frame("start")), exp_quat(x[3:6]))
        y[6:10] = q
        if isinstance(st, Pin):
            y[0:3] = x[0:3]
            y[10:13] = self.get(v, "start.position", 3) / L
            return y
        R = rotation(q)
        y[0:3] = -self.get(v, "start.force", 3) / Fs
        y[3:6] = -(R.T @ self.get(v, "start.moment", 3)) / Ms
        y[10:13] = x[0:3]
        return y

    def end_residual(self, y1: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The six conditions at s = 1 (zero at a solution); y1 (..., 13) gives (..., 6)."""
        end = self.problem.end
        Fs, Ms, L = self.scales.force, self.scales.moment, self.scales.length
        if isinstance(end, Free):
            R = rotation(y1[..., 6:10])
            m = np.einsum("...ij,...j->...i", R, y1[..., 3:6])
            return np.concatenate((y1[..., 0:3] - self.get(v, "end.force", 3) / Fs,
                                   m - self.get(v, "end.moment", 3) / Ms), axis=-1)
        dr = y1[..., 10:13] - self.get(v, "end.position", 3) / L
        if isinstance(end, Pin):
            return np.concatenate((dr, y1[..., 3:6]), axis=-1)
        qt = self.end_quaternion(v, "end")
        rel = quat_mul(conj(qt), y1[..., 6:10])
        sign = np.where(np.real(rel[..., :1]) >= 0, 1.0, -1.0)
        return np.concatenate((dr, sign * rel[..., 1:]), axis=-1)

    def segments(self, per_section: int) -> tuple[np.ndarray, np.ndarray]:
        """Shooting nodes s_0 = 0 < ... < s_K = 1 (every section in ``per_section`` pieces or
        more, by its share) and the section of each segment."""
        b = self.breaks()
        nodes, owner = [0.0], []
        nsec = len(b) - 1
        for i in range(nsec):
            k = max(1, int(math.ceil(per_section * (b[i + 1] - b[i]) * nsec - 1e-9)))
            for j in range(1, k + 1):
                nodes.append(b[i] + (b[i + 1] - b[i]) * j / k)
                owner.append(i)
        return np.array(nodes), np.array(owner, dtype=int)


def quaternion_of_any(R: np.ndarray) -> np.ndarray:
    """quaternion_of for a real or complex-stepped rotation: the real quaternion plus the
    first-order change (q dtheta / 2 with [dtheta] = R0^T dR, exact for a complex step)."""
    R0 = np.real(R)
    q0 = quaternion_of(R0)
    if not np.iscomplexobj(R):
        return q0
    W = R0.T @ np.imag(R)  # skew to first order
    dth = np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2
    return q0 + 1j * 0.5 * quat_mul(q0, np.concatenate(([0.0], dth)))


def clamp_frame(tangent: np.ndarray, normal: np.ndarray | None, twist: Any) -> np.ndarray:
    """The frame (columns d1, d2, d3) of a clamp: d1 along the tangent, d2 the normal made
    perpendicular (None: the axis least along d1) turned by twist about d1 (any dtype)."""
    d1 = tangent / norm(tangent)
    trial = np.eye(3)[int(np.argmin(np.abs(np.real(d1))))] if normal is None else normal
    d2 = trial - (trial @ d1) * d1
    d2 = d2 / norm(d2)
    d3 = np.cross(d1, d2)
    c, s = np.cos(twist), np.sin(twist)
    return np.column_stack((d1, c * d2 + s * d3, -s * d2 + c * d3))


POSITIVE = ("length", "bending", "torsion", "share")  # numbers that must stay > 0


def positive(key: str) -> bool:
    """Whether the number at key must be > 0 (a length, a stiffness, a section's share)."""
    return key.split(".")[-1].split("[")[0] in POSITIVE


def key_unit(key: str, scales: Scales) -> float:
    """The scale of the number at a key, in the user's units (for continuation's arclength):
    forces, moments, lengths, the load per length, stiffnesses, curvatures; 1 for angles and
    directions."""
    L, B = scales.length, scales.bending
    leaf = key.split(".")[-1].split("[")[0]
    units = {"force": B / L**2, "moment": B / L, "position": L, "length": L, "weight": B / L**3,
             "radius": L, "bending": B, "torsion": B, "curvature": 1.0 / L}
    return units.get(leaf, 1.0)
