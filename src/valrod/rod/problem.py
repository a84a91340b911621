"""The rod problem as a value: its controls, its end conditions, its outputs.

A ``Problem`` is what the shooting (``shooting.evaluate``), the bordered Newton
(``solver.newton``) and continuation need to know about a boundary-value problem of the
Kirchhoff rod clamped at s = 0 (q = identity, r = 0; unknowns F(0), M(0) and the states at
the interior nodes, ``shooting``):

- the names of its controls (the parameters that continuation may free) and their
  work-conjugate loads;
- the rate at which the arc-length fraction s runs (every derivative d/ds carries it) and
  its derivative with respect to each control;
- the six end conditions at s = 1, with their Jacobians with respect to the state there and
  to each control;
- its outputs (loads read off the unknowns), its spurious roots, the admissible range of its
  controls and a start for Newton.

Two problems are defined. ``VAL``: the variable-arc-length elastica of the paper (controls st
and phi; lengths by the span L, forces by EI/L^2, moments by EI/L; rate st). ``FIXED_LENGTH``:
the classical clamped rod of fixed length l whose end is pushed in by d and turned by phi
(lengths by l, forces by EI/l^2, moments by EI/l; rate 1). The two are the same equilibria
seen in two scalings (st = 1/(1 - d), T_l = T st^2, Q_l = Q st): ``studies.clamped_rod_path``
continues the fixed-length problem in d and shows each row as the VAL state too
(``val_unknowns``), a test of the solver's genericity against the VAL path.

Both have the rotational symmetry about the x axis (``model.symmetry_generator``), which
makes every shooting Jacobian singular and is removed by the phase condition and the
unfolding column of ``solver.Bordering``; both start Newton from the planar buckled shape.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from valrod.rod.equations import N_STATE, symmetry_generator

N_END = 6  # end conditions at s = 1: three of position, three of rotation

Params = Mapping[str, float]


@dataclass(frozen=True)
class Output:
    """A load read off the unknowns: component ``index`` of the state at the clamp."""

    name: str
    index: int
    description: str

    def of(self, u: np.ndarray) -> float:
        """Its value at the unknowns u (or its rate along a tangent of u)."""
        return float(u[self.index])


@dataclass(frozen=True)
class Control:
    """A control: what is imposed (``imposed``, e.g. the angle) and the work-conjugate load
    (``load``, e.g. the torque) that is imposed instead when the control is left free."""

    name: str
    imposed: str
    load: str
    conjugate: str  # the conjugate load's name (an output, or P, ``loads``)
    lower: float = -math.inf  # the least value a path in it lands on (its bound inside)
    upper: float = math.inf  # the greatest


@dataclass(frozen=True, eq=False)
class Problem:
    """A boundary-value problem of the clamped Kirchhoff rod (module docstring).

    ``rate(params)`` is the factor of d/ds; ``rate_derivative[c]`` its derivative with respect
    to control c (constant). ``end_residual(y1, params)`` (6,) and ``end_jacobian(y1, params)``
    -> (d/dy1 (6, 13), {control: d/dcontrol (6,)}) are the end conditions; ``spurious(y1,
    params)`` is True at a root that solves them for a different control value;
    ``inadmissible(params)`` names what is wrong with a control value (None if it is fine).
    ``symmetry`` is the generator of its continuous symmetry acting on states (..., 13) (which
    the phase condition fixes); ``guess(params, segments, integration)`` the unknowns Newton
    starts from when given none. A problem is one of ``PROBLEMS`` (its ``key``): it pickles
    by that key, so that results that carry it cross to other processes.
    """

    key: str
    name: str
    description: str
    controls: tuple[Control, ...]
    outputs: Mapping[str, Output]
    rate: Callable[[Params], float]
    rate_derivative: Mapping[str, float]
    end_residual: Callable[[np.ndarray, Params], np.ndarray]
    end_jacobian: Callable[[np.ndarray, Params], tuple[np.ndarray, dict[str, np.ndarray]]]
    spurious: Callable[[np.ndarray, Params], bool]
    inadmissible: Callable[[Params], str | None]
    symmetry: Callable[[np.ndarray], np.ndarray]
    guess: Callable[[Params, int, Any], np.ndarray]

    @property
    def control_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.controls)

    def control(self, name: str) -> Control:
        """The control called ``name`` (ValueError naming the problem's controls otherwise)."""
        for c in self.controls:
            if c.name == name:
                return c
        raise ValueError(f"{self.name} has no control {name!r}; its controls are "
                         f"{', '.join(self.control_names)}")

    def output(self, name: str, u: np.ndarray) -> float:
        """Output ``name`` at the unknowns u."""
        return self.outputs[name].of(u)

    def output_values(self, u: np.ndarray) -> dict[str, float]:
        """Every output at the unknowns u, by name (in the problem's own scaling)."""
        return {name: out.of(u) for name, out in self.outputs.items()}

    def __repr__(self) -> str:
        return f"Problem({self.name}: controls {', '.join(self.control_names)})"

    def __reduce__(self) -> tuple[Callable[[str], Problem], tuple[str]]:
        return problem_named, (self.key,)


def _rotation_rows(y1: np.ndarray, phi: float) -> tuple[float, float, float]:
    """q(1) = (cos phi/2, sin phi/2, 0, 0) up to sign: q2 = q3 = 0 and q1 c - q0 s = 0."""
    c, s = math.cos(phi / 2), math.sin(phi / 2)
    return float(y1[8]), float(y1[9]), float(y1[7] * c - y1[6] * s)


def _sleeve_residual(y1: np.ndarray, x_end: float, phi: float) -> np.ndarray:
    """r(1) = (x_end, 0, 0) and q(1) the sleeve's rotation by phi about x."""
    return np.array([y1[10] - x_end, y1[11], y1[12], *_rotation_rows(y1, phi)])


def _sleeve_jacobian(y1: np.ndarray, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """d(_sleeve_residual)/dy1 (6, 13) and d/dphi (6,)."""
    c, s = math.cos(phi / 2), math.sin(phi / 2)
    B = np.zeros((N_END, N_STATE))
    B[0, 10] = B[1, 11] = B[2, 12] = 1.0
    B[3, 8] = B[4, 9] = 1.0
    B[5, 6] = -s
    B[5, 7] = c
    dphi = np.zeros(N_END)
    dphi[5] = -0.5 * (y1[7] * s + y1[6] * c)
    return B, dphi


def _turned_by_phi_plus_2pi(y1: np.ndarray, params: Params) -> bool:
    """q(1) = -(sleeve quaternion): the rotation phi + 2 pi, not phi."""
    phi = params["phi"]
    return bool(y1[6] * math.cos(phi / 2) + y1[7] * math.sin(phi / 2) < 0.0)


_ANGLE = Control("phi", "angle", "torque", "Q")
_OUTPUTS = {
    "Q": Output("Q", 3, "torque M1(0), conserved along the rod"),
    "T": Output("T", 0, "axial force F1(0) = F1(1)"),
}

# ------------------------------------------------------------------ VAL elastica

def _val_end(y1: np.ndarray, params: Params) -> np.ndarray:
    return _sleeve_residual(y1, 1.0, params["phi"])


def _val_end_jacobian(y1: np.ndarray, params: Params) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    B, dphi = _sleeve_jacobian(y1, params["phi"])
    return B, {"phi": dphi}


def _val_guess(params: Params, segments: int, integration: Any) -> np.ndarray:
    """The planar buckled shape at st (the closed-form clamp values, integrated to the nodes),
    whatever phi: Newton twists it."""
    from valrod.rod.planar import planar_guess

    return planar_guess(params["st"], segments, integration)


def _val_inadmissible(params: Params) -> str | None:
    st = params["st"]
    if not st >= 1.0:  # also nan
        return f"st = {st:g} < 1: the rod is shorter than the span"
    return None


def _st(params: Params) -> float:
    return params["st"]


def _one(params: Params) -> float:
    return 1.0


VAL = Problem(
    key="val",
    name="VAL elastica",
    description="rod of length st L clamped at 0, sliding through a sleeve at x = L that turns "
                "it by phi (lengths by L, forces by EI/L^2, moments by EI/L)",
    controls=(Control("st", "length", "pull", "P", lower=1.0 + 1e-9), _ANGLE),
    outputs=_OUTPUTS,
    rate=_st,
    rate_derivative={"st": 1.0},
    end_residual=_val_end,
    end_jacobian=_val_end_jacobian,
    spurious=_turned_by_phi_plus_2pi,
    inadmissible=_val_inadmissible,
    symmetry=symmetry_generator,
    guess=_val_guess,
)

# ------------------------------------------------------------------ fixed-length rod


def _fixed_end(y1: np.ndarray, params: Params) -> np.ndarray:
    return _sleeve_residual(y1, 1.0 - params["d"], params["phi"])


def _fixed_end_jacobian(y1: np.ndarray, params: Params) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    B, dphi = _sleeve_jacobian(y1, params["phi"])
    dd = np.zeros(N_END)
    dd[0] = 1.0
    return B, {"d": dd, "phi": dphi}


def _fixed_guess(params: Params, segments: int, integration: Any) -> np.ndarray:
    """The VAL planar start at st = 1/(1 - d), rescaled to the rod's length."""
    st = 1.0 / (1.0 - params["d"])
    return fixed_length_unknowns(_val_guess({"st": st}, segments, integration), st)


def _fixed_inadmissible(params: Params) -> str | None:
    d = params["d"]
    if not 0.0 <= d < 1.0:  # also nan
        return f"end shortening d = {d:g} outside [0, 1) (scaled by the rod's length)"
    return None


FIXED_LENGTH = Problem(
    key="fixed_length",
    name="fixed-length clamped rod",
    description="rod of length l clamped at both ends, the far end pushed in by d l and turned "
                "by phi (lengths by l, forces by EI/l^2, moments by EI/l)",
    controls=(Control("d", "end shortening", "axial force", "T", lower=1e-9, upper=1.0 - 1e-9), _ANGLE),
    outputs=_OUTPUTS,
    rate=_one,
    rate_derivative={},
    end_residual=_fixed_end,
    end_jacobian=_fixed_end_jacobian,
    spurious=_turned_by_phi_plus_2pi,
    inadmissible=_fixed_inadmissible,
    symmetry=symmetry_generator,
    guess=_fixed_guess,
)

PROBLEMS = {p.key: p for p in (VAL, FIXED_LENGTH)}


def problem_named(key: str) -> Problem:
    """The problem whose key is ``key`` (ValueError listing the keys otherwise)."""
    try:
        return PROBLEMS[key]
    except KeyError:
        raise ValueError(f"no problem {key!r}; the problems are {', '.join(PROBLEMS)}") from None


def fixed_length_unknowns(u: np.ndarray, st: float) -> np.ndarray:
    """The shooting unknowns of a VAL state at st in the fixed-length problem's scaling
    (F by st^2, M by st, r by 1/st; q unchanged), node for node: s is the same fraction
    of the rod's length in both."""
    v = np.asarray(u, dtype=float).copy()
    v[0:3] *= st * st
    v[3:6] *= st
    rest = v[6:].reshape(-1, N_STATE)
    rest[:, 0:3] *= st * st
    rest[:, 3:6] *= st
    rest[:, 10:13] /= st
    return v


def val_unknowns(v: np.ndarray, st: float) -> np.ndarray:
    """The inverse of ``fixed_length_unknowns``: the unknowns of a fixed-length state as those of
    the VAL state at st = 1/(1 - d) (F by 1/st^2, M by 1/st, r by st)."""
    u = np.asarray(v, dtype=float).copy()
    u[0:3] /= st * st
    u[3:6] /= st
    rest = u[6:].reshape(-1, N_STATE)
    rest[:, 0:3] /= st * st
    rest[:, 3:6] /= st
    rest[:, 10:13] *= st
    return u
