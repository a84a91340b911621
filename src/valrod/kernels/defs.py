"""Sizes and status codes shared by the compiled kernels and their Python callers.

Plain Python (no numba): the kernels (``integrate``, ``stability``) read these as
compile-time constants, and the callers read them through ``valrod.kernels.compiled`` whether the
kernels come from the ahead-of-time module or from numba.
"""

from __future__ import annotations

N = 13  # rod state: F (3), M (3), quaternion q (4), position r (3)
NFIELD = 5  # Jacobi fields propagated by the stability sweep (the sixth is analytic)
MAX_CONJUGATE = 256  # capacity of the sweep's conjugate-point buffer

# Every kernel returns one of these statuses; STATUS_MESSAGES is the one table of what
# they mean (shooting, stability and Equilibrium.shape report through status_message).
STATUS_OK = 0
STATUS_TOO_MANY_STEPS = 1
STATUS_STEP_TOO_SMALL = 2
STATUS_NOT_FINITE = 3
STATUS_BAD_INPUT = 4
STATUS_BAD_STEP = 5

STATUS_MESSAGES = {
    STATUS_OK: "integration completed",
    STATUS_TOO_MANY_STEPS: "too many integration steps (the step budget max_steps is exhausted)",
    STATUS_STEP_TOO_SMALL: ("integration step size underflow (the solution varies too fast to be "
                            "resolved in double precision)"),
    STATUS_NOT_FINITE: "the rod state overflowed to a non-finite value during integration",
    STATUS_BAD_INPUT: ("non-finite or invalid input to the integrator (start state, st, alpha, "
                       "interval, tolerances, or a zero or overflowing quaternion)"),
    STATUS_BAD_STEP: "the integrator's step size became non-finite",
}


def status_message(status: int) -> str:
    """What a kernel status means (one line, for error messages)."""
    return STATUS_MESSAGES.get(int(status), f"unknown integrator status {int(status)}")
