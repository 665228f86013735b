"""The lowest layer's array helpers: read-only copies and validated symmetric gain matrices."""

from __future__ import annotations

import numpy as np

from manitrack.errors import GainError


def readonly(a) -> np.ndarray:
    """A read-only float copy of ``a``: the arrays of immutable values."""
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


def as_matrix(name: str, K, names: tuple[str, ...], *, what: str = "joint", hint: str = "",
              semidefinite: bool = False) -> np.ndarray:
    """A symmetric positive definite (or ``semidefinite``) (n, n) matrix from one value, n values
    (its diagonal) or the matrix; refused (GainError) naming the ``what`` (joint, parameter...)
    at fault, with ``hint`` after a bad diagonal entry."""
    n = len(names)
    K = np.asarray(K, dtype=float)
    if K.ndim == 0:
        K = np.full(n, float(K))
    if K.ndim == 1:
        if K.shape != (n,):
            listed = list(names) if n <= 12 else f"{', '.join(names[:3])}, ..."
            raise GainError(f"{name} has {K.size} entries, expected {n} (one per {what}: "
                            f"{listed}) or one value")
        K = np.diag(K)
    if K.shape != (n, n):
        raise GainError(f"{name} must be a scalar, ({n},) or ({n}, {n}); got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        rows = sorted({int(i) for i in np.argwhere(~np.isfinite(K))[:, 0]})
        raise GainError(f"{name} is not finite for {what}s {[names[i] for i in rows][:12]}")
    if not np.allclose(K, K.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(K).max())):
        i, j = np.unravel_index(np.argmax(np.abs(K - K.T)), K.shape)
        raise GainError(
            f"{name} is not symmetric: entry ({names[i]}, {names[j]}) = {K[i, j]} but "
            f"({names[j]}, {names[i]}) = {K[j, i]}; pass a symmetric matrix, e.g. (K + K^T) / 2"
        )
    definite, rel = ("semidefinite", ">=") if semidefinite else ("definite", ">")
    bad = np.flatnonzero(np.diag(K) < 0 if semidefinite else np.diag(K) <= 0)
    if bad.size:
        raise GainError(f"{name} is not positive {definite}: its entry for {what} "
                        f"{names[bad[0]]!r} is {K[bad[0], bad[0]]} (must be {rel} 0){hint}")
    eig, vec = np.linalg.eigh(K)
    if eig[0] < -1e-12 * np.abs(K).max() if semidefinite else eig[0] <= 0:
        worst = names[int(np.argmax(np.abs(vec[:, 0])))]
        raise GainError(
            f"{name} is not positive {definite} (smallest eigenvalue {eig[0]:.3g}, mostly along "
            f"{what} {worst!r}); reduce its off-diagonal terms"
        )
    return K
