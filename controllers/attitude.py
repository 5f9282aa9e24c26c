"""From a desired acceleration vector and yaw to collective thrust and desired roll and pitch."""

from __future__ import annotations

import math

import numpy as np


def invert_thrust_vector(ux: float, uy: float, uz: float, yaw: float) -> tuple[float, float, float]:
    """Collective acceleration and desired roll and pitch that produce an acceleration vector.

    Exact inversion (no small-angle approximation) of ``u1·R(φ, θ, ψ)·e_z``, with the
    paper's u1y corrected to ``u1(cosφ sinθ sinψ − sinφ cosψ)``:
    ``U = ‖u‖``, ``φ = asin((ux sinψ − uy cosψ)/U)``, ``θ = atan2(ux cosψ + uy sinψ, uz)``.

    Args:
      ux, uy, uz: desired thrust acceleration in world axes, gravity already added to uz, m/s².
      yaw: desired yaw ψ, rad.

    Returns:
      (U in m/s², roll φ in rad, pitch θ in rad); roll and pitch are 0 when U = 0.
    """
    magnitude = math.sqrt(ux * ux + uy * uy + uz * uz)
    if magnitude == 0.0:
        return 0.0, 0.0, 0.0
    sy, cy = math.sin(yaw), math.cos(yaw)
    ratio = (ux * sy - uy * cy) / magnitude
    roll = math.asin(1.0 if ratio > 1.0 else -1.0 if ratio < -1.0 else ratio)
    pitch = math.atan2(ux * cy + uy * sy, uz)
    return magnitude, roll, pitch


def thrust_vector(magnitude: float, roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """World-axes acceleration of a thrust of ``magnitude`` (m/s²) along body z at ZYX attitude (rad)."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    sy, cy = math.sin(yaw), math.cos(yaw)
    return (
        magnitude * (cr * sp * cy + sr * sy),
        magnitude * (cr * sp * sy - sr * cy),
        magnitude * cr * cp,
    )


def invert_thrust_vector_many(ux: np.ndarray, uy: np.ndarray, uz: np.ndarray, yaw: np.ndarray | float):
    """:func:`invert_thrust_vector` over N vehicles (arrays of shape (N,); ``yaw`` may be one float shared by all),
    in the same order of operations."""
    magnitude = np.sqrt(ux * ux + uy * uy + uz * uz)
    if isinstance(yaw, float):  # a shared reference: one sine and cosine
        sy, cy = math.sin(yaw), math.cos(yaw)
    else:
        sy, cy = np.sin(yaw), np.cos(yaw)
    zero = None if magnitude.all() else magnitude == 0.0
    ratio = (ux * sy - uy * cy) / (magnitude if zero is None else np.where(zero, 1.0, magnitude))
    roll = np.arcsin(np.minimum(np.maximum(ratio, -1.0), 1.0))  # ufuncs: np.clip's wrapper costs more
    pitch = np.arctan2(ux * cy + uy * sy, uz)
    if zero is None:
        return magnitude, roll, pitch
    return magnitude, np.where(zero, 0.0, roll), np.where(zero, 0.0, pitch)
