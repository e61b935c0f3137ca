"""The one balanced eigendecomposition that the FRF evaluator and the exact simulation share."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgebal


@dataclass(frozen=True, eq=False)
class BalancedEig:
    """Eigendecomposition of ``D^-1 A D`` (``D = diag(scale)``): ``A = (D V) diag(lam) (V^-1 D^-1)``.

    Attributes
    ----------
    lam : (n,) complex ndarray
        Eigenvalues [1/s].
    V, Vinv : (n, n) complex ndarray
        Eigenbasis of the balanced matrix and its inverse.
    scale : (n,) ndarray
        The balancing's power-of-two diagonal.
    cond : float
        1-norm condition number of the eigenbasis, ``|V|_1 |V^-1|_1``.
    """

    lam: np.ndarray
    V: np.ndarray
    Vinv: np.ndarray
    scale: np.ndarray
    cond: float


def balanced_eig(A: np.ndarray) -> BalancedEig:
    """Diagonalise ``A`` after balancing it by an exact power-of-two diagonal similarity (LAPACK ``dgebal``).

    Positions and speeds differ by the modal frequencies (up to 1e3 here); balancing improves the
    conditioning of the eigenbasis ten-fold.

    Parameters
    ----------
    A : (n, n) ndarray
        The matrix.

    Returns
    -------
    BalancedEig
        Eigenvalues (n,), eigenvectors (n, n) of ``A`` (not of the balanced matrix) and their inverse.

    Raises
    ------
    numpy.linalg.LinAlgError
        The balancing or the eigendecomposition failed.
    """
    Ab, _, _, s, info = dgebal(np.asarray(A, dtype=float), scale=1, permute=0)
    if info != 0:
        msg = f"eigenvalue balancing failed (LAPACK info {info})"
        raise np.linalg.LinAlgError(msg)
    lam, V = np.linalg.eig(Ab)
    Vinv = np.linalg.inv(V)
    cond = float(np.abs(V).sum(axis=0).max() * np.abs(Vinv).sum(axis=0).max())
    return BalancedEig(lam=lam, V=V, Vinv=Vinv, scale=s, cond=cond)


def exprel(x: np.ndarray) -> np.ndarray:
    """(exp(x) - 1)/x with its limit 1 at 0, elementwise (complex), accurate where x is small.

    The zero-order hold's input factor of a mode: int_0^h exp(lam s) ds = h exprel(lam h).

    Parameters
    ----------
    x : ndarray
        Any shape, real or complex.

    Returns
    -------
    ndarray
        The same shape.
    """
    x = np.asarray(x)
    small = np.abs(x) < 1e-8
    safe = np.where(small, 1.0, x)
    return np.where(small, 1.0 + x / 2.0, np.expm1(safe) / safe)
