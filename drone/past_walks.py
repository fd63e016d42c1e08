"""The velocities the tracker held for each beacon at the motion detector's recent rounds
(:mod:`drone.motion_state`), with their covariances: a window's test weighs rest against
the walk held at the window's start, before the readings it tests could pull the fit
toward a stop. Pure: arrays in, arrays out."""

from __future__ import annotations

import numpy as np

from drone.kernels import ridge_inverse


class PastWalks:
    """A ring of ``rounds`` rounds: when each was made and every slot's velocity and the
    information on it then (a slot not given at a round: zero, with no information). The
    information is inverted once, when the round is kept: each round serves the windows
    of many later ones."""

    def __init__(self, capacity: int, rounds: int) -> None:
        self._t = np.full(rounds, -np.inf)
        """When each kept round was made (-inf: none kept there)."""
        self._v = np.zeros((capacity, rounds, 2))
        self._info = np.zeros((capacity, rounds, 2, 2))
        self._next = 0

    def grown(self, capacity: int) -> PastWalks:
        """The same rounds, room for ``capacity`` slots."""
        out = PastWalks(capacity, len(self._t))
        n = len(self._v)
        out._t, out._next = self._t.copy(), self._next
        out._v[:n], out._info[:n] = self._v, self._info
        return out

    def forget(self) -> None:
        """Drop every round (the walk before a change of state is not the one after it)."""
        self._t[:] = -np.inf

    def clear(self, slot: int) -> None:
        self._v[slot] = 0.0
        self._info[slot] = 0.0

    def keep(self, t_s: float, slots: np.ndarray, v: np.ndarray, cov: np.ndarray | None) -> None:
        """The round at ``t_s``: (k, 2) velocities of ``slots`` and their (k, 2, 2)
        covariances (None: not known)."""
        i = self._next % len(self._t)
        self._next += 1
        self._t[i] = t_s
        self._v[:, i], self._info[:, i] = 0.0, 0.0
        self._v[slots, i] = v
        if cov is not None:
            known = np.isfinite(cov).all(axis=(1, 2))
            inverse = ridge_inverse(np.where(known[:, None, None], cov, np.eye(2)), 1e-12)
            self._info[slots, i] = np.where(known[:, None, None], inverse, 0.0)

    def at(self, t_s: float, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(k, 2) the velocities of ``slots`` at the newest round made by ``t_s`` (the
        oldest kept where none is that old) and (k, 2, 2) the information on them (zero
        where their covariance is not known). Needs a round kept."""
        kept = np.isfinite(self._t)
        old = kept & (self._t <= t_s + 1e-9)
        if old.any():
            j = int(np.argmax(np.where(old, self._t, -np.inf)))
        else:
            j = int(np.argmin(np.where(kept, self._t, np.inf)))
        return self._v[slots, j], self._info[slots, j]
