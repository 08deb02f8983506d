"""Discrete norms of particle values, weighted by the particles' volumes.

``l1(w, e) = sum_i w_i |e_i| / sum_i w_i`` (the mean absolute value over the domain: the L1 norm
of the piecewise-constant field divided by the length covered) and ``linf(e) = max_i |e_i|``;
:func:`errors` gives both for the depth and the discharge against a reference. NumPy, float64.
"""

from __future__ import annotations

import numpy as np


def l1(w, e) -> float:
    """``sum_i w_i |e_i| / sum_i w_i``."""
    w = np.asarray(w, np.float64)
    return float(np.sum(w * np.abs(np.asarray(e, np.float64))) / np.sum(w))


def linf(e) -> float:
    """``max_i |e_i|``."""
    return float(np.max(np.abs(np.asarray(e, np.float64))))


def errors(w, h, q, h_ref, q_ref) -> dict:
    """L1 (:func:`l1`) and L-infinity errors of ``h`` and ``q`` against ``h_ref``, ``q_ref``:
    ``{"l1_h", "linf_h", "l1_q", "linf_q"}``."""
    dh = np.asarray(h, np.float64) - np.asarray(h_ref, np.float64)
    dq = np.asarray(q, np.float64) - np.asarray(q_ref, np.float64)
    return {"l1_h": l1(w, dh), "linf_h": linf(dh), "l1_q": l1(w, dq), "linf_q": linf(dq)}
