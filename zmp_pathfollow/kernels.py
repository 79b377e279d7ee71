"""Compiled arithmetic of the simulator's hot loop (numba), between the Pinocchio calls.

The closed loop works on the native state of the re-rooted stance model (`model.StanceModel`):

    x = (0, 0, 0, y, 0, 0, 0, ẏ, s, ṡ)  (20 values: q9 = x[:9], v9 = x[9:18], the root at rest)

so that x[:9] and x[9:18] go to Pinocchio as they are. Every dynamic quantity (M_f, h_f, ÿ) comes
from Pinocchio; these kernels only do the scalar glue a Python loop would spend microseconds on in
numpy calls on 6-vectors: the path polynomial, the finite-time feedback ψ, eq. 28, eq. 29 and the
RK4 combinations. `tests/test_fastpath.py` checks them against the numpy reference
(`Controller.compute`, the reference simulator) to round-off.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Size of the native state (q9, v9, s, ṡ).
STATE_SIZE = 20
#: Offsets of y, ẏ, s, ṡ in the native state.
Y0, DY0, S_IDX, DS_IDX = 3, 12, 18, 19


@njit(cache=True)
def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


@njit(cache=True)
def control_law(stack: np.ndarray, x: np.ndarray, Mf: np.ndarray, hf: np.ndarray, params: np.ndarray,
                tau: np.ndarray) -> tuple[float, float, float]:
    """Eqs. 17-29 in native coordinates; writes τ_y into `tau`, returns (s̈, den, |a| |y_d'|).

    `params` = (l_d(0) [m], dl_d/ds [m], ν, ε [s]) (one array: each argument costs a dispatch check).

    `stack` (18 x (d+1), highest power first) holds y_d, y_d', y_d'' = S q_d, S q_d', S q_d''.
    e = y_d(s) - y, ė = y_d' ṡ - ẏ, v = y_d'' ṡ² + ψ(e, ė) (ψ is odd per joint: ψ(S e) = S ψ(e)),
    a = M_f[2, 3:] + l_d M_f[1, 3:], b = h_f[2] + l_d h_f[1] (M_y + l_d F_z = a ÿ + b),
    s̈ = -(a·v + b) / (a·y_d'), τ_y = M_f[3:, 3:] (y_d' s̈ + v) + h_f[3:].
    """
    zmp_start, zmp_slope, nu, epsilon = params[0], params[1], params[2], params[3]
    s = x[S_IDX]
    ds = x[DS_IDX]
    ncol = stack.shape[1]
    p = np.empty(18)
    for r in range(18):
        acc = 0.0
        for c in range(ncol):  # Horner
            acc = acc * s + stack[r, c]
        p[r] = acc
    l_d = zmp_start + zmp_slope * s
    e2 = 2.0 - nu
    inv_eps2 = 1.0 / (epsilon * epsilon)
    v = np.empty(6)
    den = 0.0
    num = hf[2] + l_d * hf[1]
    aa = 0.0
    tt = 0.0
    for j in range(6):
        e = p[j] - x[Y0 + j]
        de = p[6 + j] * ds - x[DY0 + j]
        yv = epsilon * de
        ay = abs(yv)
        sy = _sign(yv)
        phi = e + sy * ay ** e2 / e2
        psi = (sy * ay ** nu + _sign(phi) * abs(phi) ** (nu / e2)) * inv_eps2
        v[j] = p[12 + j] * (ds * ds) + psi
        a = Mf[2, 3 + j] + l_d * Mf[1, 3 + j]
        den += a * p[6 + j]
        num += a * v[j]
        aa += a * a
        tt += p[6 + j] * p[6 + j]
    sddot = -num / den if den != 0.0 else 0.0
    for i in range(6):
        acc = hf[3 + i]
        for j in range(6):
            acc += Mf[3 + i, 3 + j] * (p[6 + j] * sddot + v[j])
        tau[i] = acc
    return sddot, den, math.sqrt(aa * tt)


@njit(cache=True)
def derivative(x: np.ndarray, ddy: np.ndarray, sddot: float, k: np.ndarray) -> None:
    """k = ẋ = (0, ẏ, 0, ÿ, ṡ, s̈) at the native state x."""
    for j in range(6):
        k[Y0 + j] = x[DY0 + j]
        k[DY0 + j] = ddy[j]
    k[S_IDX] = x[DS_IDX]
    k[DS_IDX] = sddot


@njit(cache=True)
def axpy(x0: np.ndarray, h: float, k: np.ndarray, out: np.ndarray) -> None:
    """out = x0 + h k (an RK4 stage point)."""
    for i in range(STATE_SIZE):
        out[i] = x0[i] + h * k[i]


@njit(cache=True)
def derivative_and_stage(x: np.ndarray, ddy: np.ndarray, sddot: float, k: np.ndarray, x0: np.ndarray,
                         h: float, out: np.ndarray) -> None:
    """k = ẋ at x (`derivative`), then the next RK4 stage point out = x0 + h k."""
    derivative(x, ddy, sddot, k)
    for i in range(STATE_SIZE):
        out[i] = x0[i] + h * k[i]


@njit(cache=True)
def rk4_finish(x0: np.ndarray, h: float, k1: np.ndarray, k2: np.ndarray, k3: np.ndarray, k4: np.ndarray,
               out: np.ndarray) -> bool:
    """out = x0 + h/6 (k1 + 2 (k2 + k3) + k4); True iff every entry is finite."""
    finite = True
    c = h / 6.0
    for i in range(STATE_SIZE):
        out[i] = x0[i] + c * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
        if not math.isfinite(out[i]):
            finite = False
    return finite
