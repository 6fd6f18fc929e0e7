"""State order for Stone Soup: raytrack's ``[x, y, vx, vy]`` ↔ Stone Soup's ``[x, vx, y, vy]``.

raytrack's constant-velocity state is ``[x, y, vx, vy]`` (:mod:`~raytrack.tracking.motion`);
Stone Soup's 2-D model, ``CombinedLinearGaussianTransitionModel([ConstantVelocity(q)] * 2)``,
orders it ``[x, vx, y, vy]``. The two differ by the permutation Π of
:data:`STONESOUP_ORDER` (its own inverse):

    s_ss = Π s,    P_ss = Π P Πᵀ

and the covariance rule maps a transition matrix ``F`` or a process noise ``Q`` too.
Pure numpy, Stone Soup is not imported. Arrays here are rows, ``(..., 4)`` states
(particles ``(num_particles, 4)``) and ``(..., 4, 4)`` matrices; Stone Soup's
``StateVector`` is a ``(4, 1)`` column and ``StateVectors`` are ``(4, num_particles)``:
transpose them (``np.asarray(sv).T``) on the way in and out.
"""

from __future__ import annotations

import numpy as np

from raytrack.errors import InputError
from raytrack.tracking.motion import STATE_DIM

STONESOUP_ORDER = (0, 2, 1, 3)
"""Stone Soup's component i is raytrack's component ``STONESOUP_ORDER[i]``."""

_TO = np.array(STONESOUP_ORDER)
_FROM = np.argsort(_TO)  # the inverse permutation (equal to _TO)


def _states(state: np.ndarray) -> np.ndarray:
    s = np.asarray(state, dtype=np.float64)
    if s.ndim < 1 or s.shape[-1] != STATE_DIM:
        raise InputError(f"states must have shape (..., {STATE_DIM}), got {s.shape}")
    return s


def _matrices(matrix: np.ndarray) -> np.ndarray:
    m = np.asarray(matrix, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] != (STATE_DIM, STATE_DIM):
        raise InputError(f"covariances must have shape (..., {STATE_DIM}, {STATE_DIM}), got {m.shape}")
    return m


def to_stonesoup_order(state: np.ndarray) -> np.ndarray:
    """``(..., 4)`` ``[x, y, vx, vy]`` → ``[x, vx, y, vy]`` (s_ss = Π s)."""
    return _states(state)[..., _TO]


def from_stonesoup_order(state: np.ndarray) -> np.ndarray:
    """``(..., 4)`` ``[x, vx, y, vy]`` → ``[x, y, vx, vy]`` (s = Πᵀ s_ss)."""
    return _states(state)[..., _FROM]


def covariance_to_stonesoup_order(matrix: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` covariance (or F, Q) in raytrack's order → Stone Soup's: Π P Πᵀ."""
    return _matrices(matrix)[..., _TO[:, None], _TO[None, :]]


def covariance_from_stonesoup_order(matrix: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` covariance (or F, Q) in Stone Soup's order → raytrack's: Πᵀ P_ss Π."""
    return _matrices(matrix)[..., _FROM[:, None], _FROM[None, :]]
