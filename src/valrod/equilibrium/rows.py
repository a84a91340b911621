"""The load rows of a bordered Newton: an imposed torque, tension or pull at the clamped
rod's ends, each written once (``Bordering.row`` and ``Bordering.more``).

A row is a function of the shooting's evaluation returning (value, d/du, d/d the control it
frees); the rows at the sleeve differentiate the end state by the end sensitivity of the last
segment, whose unknowns start at ``last_segment_start``. Loads in units of EI/L (torque) and
EI/L^2 (forces).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from valrod.equilibrium import shooting as sh
from valrod.equilibrium.loads import energy_density

M1_AT_CLAMP = 3  # the unknown M1(0): the torque Q (constant along an isotropic rod)

Row = Callable[[sh.Evaluation], tuple[float, np.ndarray | None, float]]
MoreRow = Callable[[sh.Evaluation], tuple[float, np.ndarray | None, dict[str, float]]]


def torque_fields(u0: np.ndarray, Q: float) -> dict[str, Any]:
    """The linear row M1(0) = Q as the pseudo-arclength fields of a ``Bordering``
    (t_u = e_M1, t_lam = 0, u_pred with M1(0) = Q), from the start u0."""
    t_u = np.zeros(u0.size)
    t_u[M1_AT_CLAMP] = 1.0
    u_pred = u0.copy()
    u_pred[M1_AT_CLAMP] = Q
    return {"t_u": t_u, "t_lam": 0.0, "u_pred": u_pred}


def torque_row(Q: float, n: int) -> MoreRow:
    """The row M1 - Q = 0 with phi free, as a row of ``Bordering.more``. M1 is constant along
    an isotropic rod, exactly so in the integration (M1' = 0 term by term), so the end of the
    first segment carries the unknown M1(0)."""
    d_u = np.zeros(n)
    d_u[M1_AT_CLAMP] = 1.0

    def row(ev: sh.Evaluation) -> tuple[float, np.ndarray | None, dict[str, float]]:
        return float(ev.ends[0][3]) - Q, d_u, {}

    return row


def last_segment_start(segments: int) -> int:
    """The index of the first unknown of the last segment (its start state after the clamp's)."""
    return 0 if segments == 1 else sh.N_CLAMP + sh.N_STATE * (segments - 2)


def _end_row(value: float, grad: np.ndarray, ev: sh.Evaluation, first: int,
             n: int) -> tuple[float, np.ndarray | None, float]:
    """(value, d/du, d/dlam) of a function of the end state with gradient ``grad`` there, by the
    end sensitivity [d y(1)/d (last segment's unknowns), d y(1)/d lam]."""
    S = ev.end_sensitivity
    if S is None:
        return value, None, 0.0
    d_u = np.zeros(n)
    d_u[first:first + S.shape[1] - 1] = grad @ S[:, :-1]
    return value, d_u, float(grad @ S[:, -1])


def tension_row(T: float, segments: int, n: int) -> Row:
    """The row F1(1) - T = 0 with phi free (``Bordering.row``); the end state does not depend
    on phi, only the end conditions do (d/dphi = 0)."""
    first = last_segment_start(segments)
    grad = np.zeros(sh.N_STATE)
    grad[0] = 1.0

    def row(ev: sh.Evaluation) -> tuple[float, np.ndarray | None, float]:
        value, d_u, _ = _end_row(float(ev.ends[-1][0]) - T, grad, ev, first, n)
        return value, d_u, 0.0

    return row


def pull_row(P: float, alpha: float, segments: int, n: int) -> Row:
    """The row P(u, st) - P = 0 with st free (``Bordering.row``), P = F1(1) + W(1)."""
    first = last_segment_start(segments)

    def row(ev: sh.Evaluation) -> tuple[float, np.ndarray | None, float]:
        y1 = ev.ends[-1]
        grad = np.zeros(sh.N_STATE)
        grad[0] = 1.0
        grad[3:6] = (alpha * y1[3], y1[4], y1[5])
        return _end_row(float(y1[0]) + energy_density(y1, alpha) - P, grad, ev, first, n)

    return row
