"""Kinematics of the symmetric five-bar linkage (paper Eq 1-5, corrected; see docs/kinematics.md).

Frame: A = (0, 0), E = (L0, 0), x to the right, z up, angles counter-clockwise from +x.
B = A + L1 (cos theta1, sin theta1), D = E + L1 (cos theta2, sin theta2) (L4 = L1),
C is where the links L2 (from B) and L3 = L2 (from D) meet.

All functions are vectorized (numpy broadcasting) and accept scalars (0-d results).
Lengths are in mm, angles in radians.  Points that cannot be reached raise
:class:`~fivebar_host.errors.UnreachableError` naming the first offending point; no
function returns NaN.

Assembly modes (elbow B, elbow F = D), each +1 or -1:
``b = sign(cross(AC, AB))``  -> +1: B lies counter-clockwise of the ray A->C ("up" when C is right of A)
``f = sign(cross(ED, EC))``  -> +1: D lies clockwise of the ray E->C ("up" when C is left of E)
The paper's device runs in mode (+1, +1), "both elbows up".

Forward-kinematics branch: ``branch = +1`` puts C to the left of the vector B->D (above the line
B-D when B is left of D), which is what the paper's Eq (1) computes; ``branch = -1`` the mirror image.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import InputError, UnreachableError

__all__ = [
    "Geometry",
    "Transmission",
    "WorkspaceMap",
    "forward",
    "inverse",
    "inverse_all",
    "reachable",
    "elbows",
    "assembly_mode",
    "jacobian",
    "transmission_angles",
    "singularity_margins",
    "workspace_map",
    "MODES",
    "parse_mode",
    "wrap_angle",
]

#: The four assembly modes, the paper's first.
MODES: tuple[tuple[int, int], ...] = ((1, 1), (1, -1), (-1, 1), (-1, -1))

#: Angles returned by :func:`inverse` lie in [WRAP_LO, WRAP_LO + 2 pi).  -90 deg keeps every link
#: pose above the base line (the device's whole range) away from the cut.
WRAP_LO_RAD = -0.5 * np.pi

#: Points exactly on the workspace boundary count as reachable despite rounding (relative).
_EDGE_TOL = 1e-12


@dataclass(frozen=True)
class Geometry:
    """Link lengths of a symmetric five-bar, mm (L4 = L1, L3 = L2)."""

    L0_mm: float
    L1_mm: float
    L2_mm: float

    def __post_init__(self) -> None:
        for name in ("L0_mm", "L1_mm", "L2_mm"):
            value = getattr(self, name)
            try:
                ok = np.isfinite(float(value)) and float(value) > 0.0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise InputError(f"geometry: {name} must be a positive finite length, got {value!r}")


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------

def wrap_angle(theta_rad: np.ndarray | float, lo_rad: float = WRAP_LO_RAD) -> np.ndarray:
    """Wrap angles (rad) into [lo_rad, lo_rad + 2 pi)."""
    two_pi = 2.0 * np.pi
    return np.mod(np.asarray(theta_rad, dtype=float) - lo_rad, two_pi) + lo_rad


def _as_float(name: str, value: object) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: not a number or array of numbers: {value!r}") from None
    if not np.all(np.isfinite(arr)):
        idx = _first_index(~np.isfinite(arr))
        raise InputError(f"{name}: non-finite value {float(arr[idx] if arr.ndim else arr.item())!r}"
                         f"{_where(idx, arr.ndim)}")
    return arr


def _first_index(mask: np.ndarray) -> tuple[int, ...]:
    flat = int(np.flatnonzero(mask)[0])
    return tuple(int(i) for i in np.unravel_index(flat, mask.shape)) if mask.ndim else ()


def _where(idx: tuple[int, ...], ndim: int) -> str:
    if ndim == 0:
        return ""
    return f" at index {idx[0] if len(idx) == 1 else idx}"


def parse_mode(mode: object) -> tuple[int, int]:
    """Check an assembly mode: a pair of +1/-1 (elbow B, elbow F), or a string like '+1,-1'."""
    if isinstance(mode, str):
        parts = [p.strip() for p in mode.split(",")]
        try:
            values = tuple(int(p) for p in parts)
        except ValueError:
            raise InputError(f"mode: expected two signs like '+1,-1', got {mode!r}") from None
    else:
        try:
            raw = tuple(mode)  # type: ignore[arg-type]
            # int(1.5) would silently read 1: a sign must already be a whole number
            if any(isinstance(v, bool) or float(v) != int(v) for v in raw):
                raise ValueError
            values = tuple(int(v) for v in raw)
        except (TypeError, ValueError, OverflowError):
            raise InputError(f"mode: expected a pair of +1/-1, got {mode!r}") from None
    if len(values) != 2 or any(v not in (1, -1) for v in values):
        raise InputError(f"mode: expected a pair of +1/-1 (elbow B, elbow F), got {mode!r}")
    return values[0], values[1]


# --------------------------------------------------------------------------------------------
# forward kinematics
# --------------------------------------------------------------------------------------------

def elbows(geom: Geometry, theta1_rad: np.ndarray | float, theta2_rad: np.ndarray | float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Elbow positions (Bx, Bz, Dx, Dz) in mm for input angles theta1, theta2 (rad)."""
    t1 = np.asarray(theta1_rad, dtype=float)
    t2 = np.asarray(theta2_rad, dtype=float)
    L1 = float(geom.L1_mm)
    return L1 * np.cos(t1), L1 * np.sin(t1), geom.L0_mm + L1 * np.cos(t2), L1 * np.sin(t2)


def _forward_raw(geom: Geometry, t1: np.ndarray, t2: np.ndarray, branch: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """FK without raising: (x_mm, z_mm, ok); x, z are finite but meaningless where not ok.

    Package-internal but stable (optimize.py, figures.py and design.py use it in hot loops).
    """
    Bx, Bz, Dx, Dz = elbows(geom, t1, t2)
    dx = Dx - Bx
    dz = Dz - Bz
    d2 = dx * dx + dz * dz                       # |BD|^2 = H^2 of the corrected Eq (1)
    with np.errstate(divide="ignore", invalid="ignore"):
        k2 = (geom.L2_mm * geom.L2_mm) / d2 - 0.25   # (h / |BD|)^2, Eq (1)'s square root argument
    ok = (d2 > 0.0) & (k2 >= -_EDGE_TOL)
    # within the edge tolerance k2 may be a hair below 0: the stretched pose, k = 0 (not NaN)
    k = branch * np.sqrt(np.where(ok, np.maximum(k2, 0.0), 0.0))
    # Eq (1): C = mid(B, D) + k * rot90(D - B)
    x = Bx + 0.5 * dx - k * dz
    z = Bz + 0.5 * dz + k * dx
    return x, z, ok


def forward(geom: Geometry, theta1_rad: np.ndarray | float, theta2_rad: np.ndarray | float,
            branch: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """End-effector C = (x_mm, z_mm) for input angles theta1, theta2 (rad), Eq (1) corrected.

    ``branch=+1`` (default, the paper's) puts C left of B->D; ``-1`` the mirror solution.
    Raises UnreachableError where the links cannot close (|BD| > 2 L2 or B = D).
    """
    if branch not in (1, -1):
        raise InputError(f"forward: branch must be +1 or -1, got {branch!r}")
    t1 = _as_float("theta1_rad", theta1_rad)
    t2 = _as_float("theta2_rad", theta2_rad)
    t1, t2 = np.broadcast_arrays(t1, t2)
    x, z, ok = _forward_raw(geom, t1, t2, branch)
    if not np.all(ok):
        idx = _first_index(~ok)
        a1 = float(np.degrees(t1[idx]))
        a2 = float(np.degrees(t2[idx]))
        Bx, Bz, Dx, Dz = elbows(geom, t1[idx], t2[idx])
        dist = float(np.hypot(Dx - Bx, Dz - Bz))
        raise UnreachableError(
            f"input angles (theta1, theta2) = ({a1:.3f}, {a2:.3f}) deg{_where(idx, t1.ndim)} cannot "
            f"be assembled: elbow distance |BD| = {dist:.3f} mm, must be in (0, 2*L2 = "
            f"{2 * geom.L2_mm:.3f}] mm")
    return x, z


# --------------------------------------------------------------------------------------------
# inverse kinematics
# --------------------------------------------------------------------------------------------

def _inverse_raw(geom: Geometry, x: np.ndarray, z: np.ndarray, mode: tuple[int, int]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """IK without raising: (theta1, theta2, ok_B, ok_F); angles finite everywhere (clipped cosines).

    Package-internal but stable (used by design.py and optimize.py).
    """
    b, f = mode
    L1 = float(geom.L1_mm)
    L2 = float(geom.L2_mm)
    # left dyad A-B-C
    rA2 = x * x + z * z
    rA = np.sqrt(rA2)
    with np.errstate(divide="ignore", invalid="ignore"):
        cA = (L1 * L1 + rA2 - L2 * L2) / (2.0 * L1 * rA)      # cos of the angle at A (beta)
    okB = (rA > 0.0) & (np.abs(cA) <= 1.0 + _EDGE_TOL)
    cA = np.where(okB, np.clip(cA, -1.0, 1.0), 1.0)
    beta = np.arctan2(np.sqrt(np.maximum(0.0, 1.0 - cA * cA)), cA)   # interior angle at A, [0, pi]
    gamma = np.arctan2(z, x)                                           # direction of A->C
    theta1 = wrap_angle(gamma + b * beta)                              # Eq (2): theta1 = gamma + beta
    # right dyad E-D-C
    ex = x - geom.L0_mm
    rE2 = ex * ex + z * z
    rE = np.sqrt(rE2)
    with np.errstate(divide="ignore", invalid="ignore"):
        cE = (L1 * L1 + rE2 - L2 * L2) / (2.0 * L1 * rE)      # cos of the angle at E (sigma)
    okF = (rE > 0.0) & (np.abs(cE) <= 1.0 + _EDGE_TOL)
    cE = np.where(okF, np.clip(cE, -1.0, 1.0), 1.0)
    sigma = np.arctan2(np.sqrt(np.maximum(0.0, 1.0 - cE * cE)), cE)
    omega = np.arctan2(z, ex)                                          # direction of E->C
    theta2 = wrap_angle(omega - f * sigma)                             # Eq (3) corrected: omega - sigma
    return theta1, theta2, okB, okF


def inverse(geom: Geometry, x_mm: np.ndarray | float, z_mm: np.ndarray | float,
            mode: Sequence[int] | str = (1, 1)) -> tuple[np.ndarray, np.ndarray]:
    """Input angles (theta1_rad, theta2_rad) that put C at (x_mm, z_mm) in assembly ``mode``.

    Eq (2)-(5) corrected.  Angles are wrapped into [-pi/2, 3 pi/2).  Raises UnreachableError
    naming the first point (and its index for arrays) that an elbow cannot reach.
    """
    m = parse_mode(mode)
    x = _as_float("x_mm", x_mm)
    z = _as_float("z_mm", z_mm)
    x, z = np.broadcast_arrays(x, z)
    t1, t2, okB, okF = _inverse_raw(geom, x, z, m)
    bad = ~(okB & okF)
    if np.any(bad):
        idx = _first_index(bad)
        px, pz = float(x[idx]), float(z[idx])
        lo, hi = abs(geom.L1_mm - geom.L2_mm), geom.L1_mm + geom.L2_mm
        if not okB[idx]:
            which, r = "A (elbow B)", float(np.hypot(px, pz))
        else:
            which, r = "E (elbow F)", float(np.hypot(px - geom.L0_mm, pz))
        raise UnreachableError(
            f"point (x, z) = ({px:.3f}, {pz:.3f}) mm{_where(idx, x.ndim)} is out of reach: distance "
            f"{r:.3f} mm from {which} must be in [{lo:.3f}, {hi:.3f}] mm")
    return t1, t2


def reachable(geom: Geometry, x_mm: np.ndarray | float, z_mm: np.ndarray | float) -> np.ndarray:
    """Boolean mask: both elbows can reach (x_mm, z_mm) (same in every mode)."""
    x, z = np.broadcast_arrays(_as_float("x_mm", x_mm), _as_float("z_mm", z_mm))
    _, _, okB, okF = _inverse_raw(geom, x, z, (1, 1))
    return okB & okF


def inverse_all(geom: Geometry, x_mm: float, z_mm: float) -> dict[tuple[int, int], tuple[float, float]]:
    """All four assembly-mode solutions of one point: {mode: (theta1_rad, theta2_rad)}."""
    return {m: tuple(float(v) for v in inverse(geom, x_mm, z_mm, m)) for m in MODES}  # type: ignore[misc]


def assembly_mode(geom: Geometry, theta1_rad: np.ndarray | float, theta2_rad: np.ndarray | float,
                  branch: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Assembly mode signs (b, f) of a pose (int arrays of +1/-1; 0 exactly on a serial singularity)."""
    x, z = forward(geom, theta1_rad, theta2_rad, branch)
    Bx, Bz, Dx, Dz = elbows(geom, theta1_rad, theta2_rad)
    b = np.sign(x * Bz - z * Bx).astype(int)                  # cross(AC, AB)
    ex = x - geom.L0_mm
    f = np.sign((Dx - geom.L0_mm) * z - Dz * ex).astype(int)  # cross(ED, EC)
    return b, f


# --------------------------------------------------------------------------------------------
# differential kinematics and singularities
# --------------------------------------------------------------------------------------------

def jacobian(geom: Geometry, theta1_rad: np.ndarray | float, theta2_rad: np.ndarray | float,
             branch: int = 1) -> np.ndarray:
    """J = d(x, z)/d(theta1, theta2), shape (..., 2, 2), mm/rad.

    From the loop constraints (C - B).(dC - dB) = 0 and (C - D).(dC - dD) = 0:
    A dC = diag(b1, b2) dtheta with rows A = (C - B), (C - D) and b1 = (C - B).dB/dtheta1,
    b2 = (C - D).dD/dtheta2.  Raises InputError at a parallel (type-2) singularity where
    det A = 0 and J is unbounded.
    """
    t1 = _as_float("theta1_rad", theta1_rad)
    t2 = _as_float("theta2_rad", theta2_rad)
    t1, t2 = np.broadcast_arrays(t1, t2)
    x, z = forward(geom, t1, t2, branch)
    Bx, Bz, Dx, Dz = elbows(geom, t1, t2)
    ux1, uz1 = x - Bx, z - Bz
    ux2, uz2 = x - Dx, z - Dz
    b1 = ux1 * (-Bz) + uz1 * Bx                       # dB/dtheta1 = (-L1 sin t1, L1 cos t1)
    b2 = ux2 * (-Dz) + uz2 * (Dx - geom.L0_mm)
    det = ux1 * uz2 - uz1 * ux2
    if np.any(det == 0.0):
        idx = _first_index(det == 0.0)
        raise InputError(f"jacobian: parallel singularity (B, C, D collinear){_where(idx, t1.ndim)}")
    J = np.empty(t1.shape + (2, 2))
    J[..., 0, 0] = uz2 * b1 / det
    J[..., 0, 1] = -uz1 * b2 / det
    J[..., 1, 0] = -ux2 * b1 / det
    J[..., 1, 1] = ux1 * b2 / det
    return J


@dataclass(frozen=True)
class Transmission:
    """Transmission angles of a pose (rad, each in [0, pi]).

    ``phi_B_rad``: angle ABC at elbow B; ``phi_D_rad``: angle EDC at elbow D (= F);
    ``mu_C_rad``: angle BCD at the end-effector.  Serial (type-1, workspace boundary)
    singularities are at phi_B or phi_D = 0 or pi; parallel (type-2, C loses stiffness)
    singularities at mu_C = 0 or pi.
    """

    phi_B_rad: np.ndarray
    phi_D_rad: np.ndarray
    mu_C_rad: np.ndarray

    @property
    def serial_margin_rad(self) -> np.ndarray:
        """Distance to the nearest serial singularity: min over B, D of min(phi, pi - phi)."""
        pb = np.minimum(self.phi_B_rad, np.pi - self.phi_B_rad)
        pd = np.minimum(self.phi_D_rad, np.pi - self.phi_D_rad)
        return np.minimum(pb, pd)

    @property
    def parallel_margin_rad(self) -> np.ndarray:
        """Distance to the parallel singularity: min(mu_C, pi - mu_C)."""
        return np.minimum(self.mu_C_rad, np.pi - self.mu_C_rad)

    @property
    def margin_rad(self) -> np.ndarray:
        """Smallest of the serial and parallel margins."""
        return np.minimum(self.serial_margin_rad, self.parallel_margin_rad)


def _angle_between(ax: np.ndarray, az: np.ndarray, bx: np.ndarray, bz: np.ndarray) -> np.ndarray:
    """Unsigned angle in [0, pi] between vectors a and b (atan2 of |cross| and dot: exact near 0, pi)."""
    return np.arctan2(np.abs(ax * bz - az * bx), ax * bx + az * bz)


def transmission_angles(geom: Geometry, theta1_rad: np.ndarray | float,
                        theta2_rad: np.ndarray | float, branch: int = 1) -> Transmission:
    """Transmission angles at B, D and C (rad) for input angles theta1, theta2 (rad)."""
    x, z = forward(geom, theta1_rad, theta2_rad, branch)
    Bx, Bz, Dx, Dz = elbows(geom, theta1_rad, theta2_rad)
    phi_B = _angle_between(-Bx, -Bz, x - Bx, z - Bz)
    phi_D = _angle_between(geom.L0_mm - Dx, -Dz, x - Dx, z - Dz)
    mu_C = _angle_between(Bx - x, Bz - z, Dx - x, Dz - z)
    return Transmission(phi_B, phi_D, mu_C)


def singularity_margins(geom: Geometry, theta1_rad: np.ndarray | float,
                        theta2_rad: np.ndarray | float, branch: int = 1
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(serial_margin_rad, parallel_margin_rad): angular distance to each kind of singularity."""
    tr = transmission_angles(geom, theta1_rad, theta2_rad, branch)
    return tr.serial_margin_rad, tr.parallel_margin_rad


# --------------------------------------------------------------------------------------------
# workspace
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class WorkspaceMap:
    """A grid map of the workspace in one assembly mode.

    ``x_mm`` (nx,), ``z_mm`` (nz,); the other fields are (nz, nx).  ``reachable``: both elbows
    reach the point; ``on_branch``: the mode's IK solution assembles on the forward branch
    (C left of B->D, the paper's Eq (1)); angles and margins are 0 where not reachable.
    """

    mode: tuple[int, int]
    x_mm: np.ndarray
    z_mm: np.ndarray
    reachable: np.ndarray
    on_branch: np.ndarray
    theta1_rad: np.ndarray
    theta2_rad: np.ndarray
    serial_margin_rad: np.ndarray
    parallel_margin_rad: np.ndarray


def workspace_map(geom: Geometry, mode: Sequence[int] | str = (1, 1),
                  x_range_mm: tuple[float, float] | None = None,
                  z_range_mm: tuple[float, float] | None = None, n: int = 201) -> WorkspaceMap:
    """Map reachability, input angles and singularity margins on an n x n grid (mm)."""
    m = parse_mode(mode)
    if int(n) < 2:
        raise InputError(f"workspace_map: n must be >= 2, got {n!r}")
    reach = geom.L1_mm + geom.L2_mm
    xr = x_range_mm or (-reach, geom.L0_mm + reach)
    zr = z_range_mm or (-reach, reach)
    xs = np.linspace(float(xr[0]), float(xr[1]), int(n))
    zs = np.linspace(float(zr[0]), float(zr[1]), int(n))
    X, Z = np.meshgrid(xs, zs)
    t1, t2, okB, okF = _inverse_raw(geom, X, Z, m)
    ok = okB & okF
    t1 = np.where(ok, t1, 0.0)
    t2 = np.where(ok, t2, 0.0)
    Bx, Bz, Dx, Dz = elbows(geom, t1, t2)
    # branch test: C left of B->D
    cross = (Dx - Bx) * (Z - Bz) - (Dz - Bz) * (X - Bx)
    on_branch = ok & (cross > 0.0)
    phi_B = _angle_between(-Bx, -Bz, X - Bx, Z - Bz)
    phi_D = _angle_between(geom.L0_mm - Dx, -Dz, X - Dx, Z - Dz)
    mu_C = _angle_between(Bx - X, Bz - Z, Dx - X, Dz - Z)
    tr = Transmission(phi_B, phi_D, mu_C)
    ser = np.where(ok, tr.serial_margin_rad, 0.0)
    par = np.where(ok, tr.parallel_margin_rad, 0.0)
    return WorkspaceMap(m, xs, zs, ok, on_branch, t1, t2, ser, par)
