"""Alpha-beta filters (Algorithm 1 of the paper), vectorised over joints.

Each row of the state is one filtered point with its own alpha and beta (the
runtime gives the wrists their own pair: hands move faster than the body).
A row without a measurement is predicted (coasting) for up to ``max_coast``
frames, its confidence shrinking, then dropped until measured again; a
measurement farther than ``gate`` from the prediction is treated as missing,
unless it lies within ``reset`` of the row's measurement of the frame before,
rejected too: two measurements that agree with each other and not with the
prediction say the prediction is what went wrong (a foot swinging faster
than the filter's velocity followed), and the row restarts from them.
"""

from __future__ import annotations

import numpy as np

from depthskel.errors import check_shape

MIN_DT = 1e-3
"""seconds: smallest time step used (guards a repeated timestamp)."""


class AlphaBetaFilter:
    """Alpha-beta filter of ``n`` points of dimension ``d``.

    Parameters
    ----------
    alpha, beta : (n,) float
        Position and velocity gains of each row.
    gate : float, metres
        Largest innovation accepted.
    max_coast : int
        Frames a row is predicted without measurement before it is dropped.
    coast_confidence : float
        Factor on a coasting row's confidence per frame.
    reset : float, metres
        Largest distance between a rejected measurement and the previous
        frame's rejected measurement of the row for the row to restart from
        them (0: never).
    coast_velocity : float
        Factor on a coasting row's velocity per frame (1: the prediction
        keeps the last velocity; a velocity learnt from a wrong measurement
        otherwise carries the row off while the gate rejects the right ones).
    """

    def __init__(self, alpha, beta, gate: float = np.inf, max_coast: int = 3, coast_confidence: float = 0.5,
                 reset: float = 0.0, coast_velocity: float = 1.0):
        self.alpha = np.asarray(alpha, dtype=np.float64)
        self.beta = np.asarray(beta, dtype=np.float64)
        check_shape("beta", self.beta, self.alpha.shape)
        self.gate = gate
        self.max_coast = max_coast
        self.coast_confidence = coast_confidence
        self.reset = reset
        self.coast_velocity = coast_velocity
        self.rejected: np.ndarray | None = None
        """(n, d) the previous frame's measurements the gate rejected (NaN rows: none)."""
        self.x: np.ndarray | None = None
        self.v: np.ndarray | None = None
        self.live = np.zeros(len(self.alpha), dtype=bool)
        self.coast = np.zeros(len(self.alpha), dtype=np.int64)
        self.conf = np.zeros(len(self.alpha))

    def predict(self, dt: float) -> np.ndarray:
        """(n, d) predicted positions after ``dt`` seconds (NaN rows are not live)."""
        if self.x is None:
            return np.full((len(self.alpha), 1), np.nan)
        out = self.x + self.v * max(dt, MIN_DT)
        out[~self.live] = np.nan
        return out

    def update(self, z: np.ndarray, conf: np.ndarray | None, dt: float,
               restarts: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Feed one frame's measurements.

        Parameters
        ----------
        z : (n, d) float, NaN rows are missing measurements
        conf : (n,) float in [0, 1] or None (1 for every measured row)
        dt : float, seconds since the previous update
        restarts : bool
            Whether this frame may restart rows (with ``reset`` > 0); its rejected measurements are remembered
            either way

        Returns
        -------
        x : (n, d) float64, filtered positions, NaN for rows not live
        conf : (n,) float64, confidence of each row (0 where NaN)
        """
        z = np.asarray(z, dtype=np.float64)
        check_shape("z", z, (len(self.alpha), None))
        measured = np.isfinite(z).all(axis=1)
        c = np.ones(len(z)) if conf is None else np.asarray(conf, dtype=np.float64)
        if self.x is None:
            self.x = np.zeros_like(z)
            self.v = np.zeros_like(z)
        dt = max(dt, MIN_DT)
        pred = self.x + self.v * dt
        resid = np.where(measured[:, None], z - pred, 0.0)
        ok = measured & self.live & (np.linalg.norm(resid, axis=1) <= self.gate)
        restart = np.zeros(len(z), dtype=bool)
        if self.reset > 0:  # the bookkeeping of restarts only when they are on
            rejected = measured & self.live & ~ok
            previous = self.rejected if self.rejected is not None and self.rejected.shape == z.shape \
                else np.full(z.shape, np.nan)
            with np.errstate(invalid="ignore"):
                restart = rejected & (np.linalg.norm(z - previous, axis=1) <= self.reset) & restarts
            self.rejected = np.where((rejected & ~restart)[:, None], z, np.nan)
        new = measured & (~self.live | restart)
        a, b = self.alpha[ok, None], self.beta[ok, None]
        self.x[ok] = pred[ok] + a * resid[ok]
        self.v[ok] = self.v[ok] + (b / dt) * resid[ok]
        self.x[new] = z[new]
        self.v[new] = 0.0
        if restart.any():  # a restart keeps the motion its two agreeing measurements show
            self.v[restart] = (z[restart] - previous[restart]) / dt
        self.conf[ok | new] = c[ok | new]
        self.coast[ok | new] = 0
        coasting = self.live & ~ok & ~restart
        self.x[coasting] = pred[coasting]
        self.v[coasting] *= self.coast_velocity
        self.coast[coasting] += 1
        self.conf[coasting] *= self.coast_confidence
        self.live = (self.live | new) & (self.coast <= self.max_coast)
        out = self.x.copy()
        out[~self.live] = np.nan
        return out, np.where(self.live, self.conf, 0.0)
