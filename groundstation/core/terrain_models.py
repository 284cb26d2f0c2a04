"""Measurement models of the terrain filter: state layout, the terrain normal, the flow models.

State ``x = [rho, v_n, v_e, v_d, g_x, g_y]`` (see :mod:`groundstation.core.terrain_filter`).

- window model: K windows' flows, ``h_k = rho (Σ_j eta'_j G_k[j]) v`` with the windows' gain
  tensors (:mod:`groundstation.core.measurement`);
- matrix model: the planar flow matrix, ``h = B8ᵀ vec(rho v eta'ᵀ)`` in an orthonormal basis B8 of
  the traceless 3x3 matrices (the flow fixes M = V nᵀ only up to a multiple of the identity).

Each model returns h(x) and its Jacobian, both linear in rho.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.frames import skew

Arr = NDArray[np.float64]

N_X = 6
I_RHO = 0
I_V = slice(1, 4)
I_G = slice(4, 6)
STATE_NAMES = ("rho_1pm", "v_n_mps", "v_e_mps", "v_d_mps", "g_x", "g_y")



def normal_of(g: ArrayLike) -> Arr:
    """eta' = (g_x, g_y, 1)/sqrt(1 + |g|^2)."""
    gx, gy = np.asarray(g, dtype=float)
    u = np.array([gx, gy, 1.0])
    return u / np.sqrt(1.0 + gx * gx + gy * gy)


def normal_jacobian(g: ArrayLike) -> Arr:
    """(3, 2) d eta'/d g."""
    gx, gy = np.asarray(g, dtype=float)
    n = np.sqrt(1.0 + gx * gx + gy * gy)
    eta = np.array([gx, gy, 1.0]) / n
    return (np.eye(3) - np.outer(eta, eta))[:, :2] / n


FlowModel = Callable[[Arr], tuple[Arr, Arr]]
"""x -> (h(x), dh/dx)"""


def flow_model(x: Arr, gains_ned: list[Arr]) -> tuple[Arr, Arr]:
    """Stacked h(x) and Jacobian H for windows with gain tensors G_k (3, 3, 3), NED."""
    rho = x[I_RHO]
    v = x[I_V]
    g = x[I_G]
    eta = normal_of(g)
    Jeta = normal_jacobian(g)
    hs, Hs = [], []
    for G in gains_ned:
        M = np.einsum("j,jab->ab", eta, G)
        Mv = M @ v
        H = np.zeros((3, N_X))
        H[:, I_RHO] = Mv
        H[:, I_V] = rho * M
        Gv = np.einsum("jab,b->aj", G, v)  # column j: G[j] @ v
        H[:, I_G] = rho * Gv @ Jeta
        hs.append(rho * Mv)
        Hs.append(H)
    return np.concatenate(hs), np.vstack(Hs)


def vec(M: Arr) -> Arr:
    return np.asarray(M).T.reshape(-1)


def _traceless_basis() -> Arr:
    """(9, 8) orthonormal basis of the column-major vecs of traceless 3x3 matrices."""
    n = vec(np.eye(3)) / np.sqrt(3.0)
    U, _, _ = np.linalg.svd(np.eye(9) - np.outer(n, n))
    return U[:, :8]


B8 = _traceless_basis()
B8T = np.ascontiguousarray(B8.T)
EYE3 = np.eye(3)
SKEW9 = np.column_stack([vec(skew(np.eye(3)[k])) for k in range(3)])
"""(9, 3): vec([dOmega]x) = SKEW9 @ dOmega"""


def matrix_model(x: Arr) -> tuple[Arr, Arr]:
    """h = B8ᵀ vec(rho v eta'ᵀ) and its Jacobian (8, 6) for the planar flow matrix measurement."""
    rho = x[I_RHO]
    v = x[I_V]
    g = x[I_G]
    eta = normal_of(g)
    m = np.outer(eta, v).reshape(9)  # vec(v eta'ᵀ), column-major: [3 j + a] = eta_j v_a
    H9 = np.empty((9, N_X))
    H9[:, I_RHO] = m
    H9[:, I_V] = rho * (eta[:, None, None] * EYE3[None, :, :]).reshape(9, 3)
    # d vec(v etaᵀ)/d eta = [3 j + a, k] -> delta_jk v_a, times d eta/d g
    H9[:, I_G] = rho * (EYE3[:, None, :] * v[None, :, None]).reshape(9, 3) @ normal_jacobian(g)
    return B8T @ (rho * m), B8T @ H9
