"""The paper's hybrid reward in plain NumPy: the peer of the reward benchmark and the reward of the
peer scripts in the latency benchmark (which must not import JAX)."""

from __future__ import annotations

import numpy as np


def numpy_r_hyb(designs: np.ndarray, pts: np.ndarray, band, w=(5.0, 5.0, 5.0, 0.5), chunk=2048):
    """The paper's hybrid reward, vectorised over designs (B, 3) and points (N, 2)."""
    w_unr, w_in, w_out, w_len = w
    dt = designs.dtype
    r2 = np.sum(pts * pts, axis=1).astype(dt)
    lo, hi = (dt.type(band[0]), dt.type(band[1]))
    out = np.empty(len(designs), dt)
    n = len(r2)
    for i in range(0, len(designs), chunk):
        l1 = designs[i : i + chunk, 0:1]
        l2 = designs[i : i + chunk, 1:2]
        rmin, rmax = np.abs(l1 - l2), l1 + l2
        r = np.sqrt(r2)[None, :]
        eps = 64 * np.finfo(dt).eps * rmax
        reach = (r >= rmin - eps) & (r <= rmax + eps)
        c = np.clip((r2[None, :] - l1 * l1 - l2 * l2) / (2 * l1 * l2), -1, 1)
        s = np.sqrt(1 - c * c)
        n_reach = reach.sum(axis=1)
        wn = np.where(n_reach > 0, (s * reach).sum(axis=1) / np.maximum(n_reach, 1), 0)
        band_pen = w_in * np.maximum(lo - rmin[:, 0], 0) ** 2 + w_out * np.maximum(rmax[:, 0] - hi, 0) ** 2
        out[i : i + chunk] = wn - band_pen - w_unr * (1 - n_reach / n) - w_len * rmax[:, 0]
    return out
