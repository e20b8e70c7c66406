"""Touch-screen calibration: the affine map raw counts → ``plate`` metres (pure Python).

One map serves the screen model (its true inverse), the driver (counts of the real
screen to metres) and the calibration tool, which fits it by least squares to N ≥ 4
points where the ball was placed at known positions.  The calibration file is a ROS
parameters YAML for the driver node, so ``--params-file config/calibration.yaml``
applies it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from ballplate_common.params import node_sections


@dataclass(frozen=True)
class AffineCalibration:
    """counts → metres: ``[x_m, y_m] = matrix @ [x_counts, y_counts, 1]``."""

    matrix: tuple[tuple[float, float, float], tuple[float, float, float]]

    def __post_init__(self) -> None:
        try:
            m = np.array(self.matrix, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"AffineCalibration.matrix must be 2×3 numbers "
                             f"(got {self.matrix!r})") from None
        if m.shape != (2, 3) or not np.all(np.isfinite(m)):
            raise ValueError(f"AffineCalibration.matrix must be a finite 2×3 matrix "
                             f"(got shape {m.shape})")
        if abs(np.linalg.det(m[:, :2])) < 1e-18:
            raise ValueError("AffineCalibration.matrix is singular: counts do not "
                             "determine a position")
        object.__setattr__(self, "matrix", tuple(tuple(float(v) for v in row) for row in m))

    @classmethod
    def from_axes(cls, counts_per_m: tuple[float, float],
                  counts_offset: tuple[float, float]) -> AffineCalibration:
        """Per-axis counts = offset + gain·metres, inverted."""
        (gx, gy), (ox, oy) = counts_per_m, counts_offset
        return cls(((1.0 / gx, 0.0, -ox / gx), (0.0, 1.0 / gy, -oy / gy)))

    def to_position(self, x_counts: ArrayLike, y_counts: ArrayLike) -> tuple[NDArray, NDArray]:
        (a, b, c), (d, e, f) = self.matrix
        xc = np.asarray(x_counts, dtype=float)
        yc = np.asarray(y_counts, dtype=float)
        return a * xc + b * yc + c, d * xc + e * yc + f

    def to_counts(self, x_m: ArrayLike, y_m: ArrayLike) -> tuple[NDArray, NDArray]:
        """Exact inverse (real-valued counts, before rounding and clipping)."""
        m = np.array(self.matrix)
        inv = np.linalg.inv(m[:, :2])
        dx = np.asarray(x_m, dtype=float) - m[0, 2]
        dy = np.asarray(y_m, dtype=float) - m[1, 2]
        return inv[0, 0] * dx + inv[0, 1] * dy, inv[1, 0] * dx + inv[1, 1] * dy


@dataclass(frozen=True)
class Fit:
    calibration: AffineCalibration
    residual_rms_m: float         # RMS distance between fitted and true positions
    residuals_m: tuple[float, ...]  # per point


def fit_affine(counts: ArrayLike, positions_m: ArrayLike) -> Fit:
    """Least-squares affine map from N ≥ 4 (x_counts, y_counts) to (x_m, y_m).

    Three points determine an affine map exactly, so at least four are needed for the
    residual to say anything about the fit.
    """
    c = np.asarray(counts, dtype=float)
    p = np.asarray(positions_m, dtype=float)
    if c.ndim != 2 or c.shape[1] != 2 or p.shape != c.shape:
        raise ValueError(f"need matching (N, 2) arrays of counts and positions, got "
                         f"{c.shape} and {p.shape}")
    if len(c) < 4:
        raise ValueError(f"need at least 4 calibration points, got {len(c)}")
    design = np.column_stack([c, np.ones(len(c))])
    if np.linalg.matrix_rank(design) < 3:
        raise ValueError("the calibration points are collinear: place them around the plate")
    coef, *_ = np.linalg.lstsq(design, p, rcond=None)
    cal = AffineCalibration(tuple(tuple(row) for row in coef.T))
    fitted = design @ coef
    dist = np.linalg.norm(fitted - p, axis=1)
    return Fit(cal, float(np.sqrt(np.mean(dist**2))), tuple(float(d) for d in dist))


PARAM = "calibration.matrix"


def write_parameters_file(path: str | Path, fit: Fit, node_name: str = "driver",
                          comment: str = "") -> None:
    """The calibration as the driver's ros__parameters (``calibration.matrix``)."""
    flat = [float(v) for row in fit.calibration.matrix for v in row]
    lines = [
        "# Touch-screen calibration: [x_m, y_m] = M @ [x_counts, y_counts, 1], M row-major.",
        f"# Written by `calibrate`; residual RMS {fit.residual_rms_m * 1e3:.3f} mm over "
        f"{len(fit.residuals_m)} points.",
    ]
    if comment:
        lines.append(f"# {comment}")
    body = yaml.safe_dump({f"/**/{node_name}": {"ros__parameters": {PARAM: flat}}},
                          default_flow_style=None, sort_keys=False)
    Path(path).write_text("\n".join(lines) + "\n" + body)


def read_parameters_file(path: str | Path, node_name: str = "driver") -> AffineCalibration:
    for section in node_sections(yaml.safe_load(Path(path).read_text()), node_name):
        flat = section[PARAM]
        return AffineCalibration((tuple(flat[0:3]), tuple(flat[3:6])))
    raise ValueError(f"{path}: no section for node '{node_name}'")
