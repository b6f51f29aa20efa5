"""Importance weights of Eq. (6): w_d proportional to exp(beta * U_d), computed stably."""

from __future__ import annotations

import numpy as np


def importance_weights(U: np.ndarray, beta: float) -> tuple[np.ndarray, float]:
    """Normalised weights and their effective sample size.

    The largest log-weight is subtracted before exponentiating (log-sum-exp), so any finite
    utilities and any ``beta >= 0`` give finite weights.

    Args:
        U: (D,) utilities of the samples.
        beta: rationality level, >= 0. ``beta = 0`` gives uniform weights (the prior's mean).

    Returns:
        ``(w, ess)``: (D,) non-negative weights summing to 1, and ``1 / sum(w**2)`` in [1, D].
    """
    logw = beta * np.asarray(U, dtype=np.float64)
    logw -= logw.max()
    w = np.exp(logw)
    w /= w.sum()
    return w, float(1.0 / np.dot(w, w))
