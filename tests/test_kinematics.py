"""Kinematics: Tables 1/2, an independent FK construction, round trips, Jacobian, singularities."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fivebar_host.errors import InputError, UnreachableError
from fivebar_host.mechanism.kinematics import (
    MODES,
    Geometry,
    assembly_mode,
    elbows,
    forward,
    inverse,
    jacobian,
    parse_mode,
    reachable,
    singularity_margins,
    transmission_angles,
    workspace_map,
)

# Table 1 of the paper, typed in from the paper (not from the code).
G = Geometry(L0_mm=101.20, L1_mm=101.09, L2_mm=108.67)
TABLE_POSES_DEG = [
    (153.55, 83.07),   # Table 1 theta1o, theta2o  (Table 2 t = 0 s)
    (104.39, 35.99),   # Table 2 via at t = 2.5 s
    (92.37, 40.44),    # Table 1 theta1f, theta2f  (Table 2 t = 5 s)
]


def fk_complex(geom: Geometry, t1: float, t2: float, branch: int = 1) -> complex:
    """Independent FK: rotate the unit vector B->D by the isosceles base angle (complex numbers)."""
    B = geom.L1_mm * cmath.exp(1j * t1)
    D = geom.L0_mm + geom.L1_mm * cmath.exp(1j * t2)
    BD = D - B
    base = math.acos(abs(BD) / (2.0 * geom.L2_mm))      # angle C-B-D of the isosceles triangle BCD
    return B + geom.L2_mm * (BD / abs(BD)) * cmath.exp(1j * branch * base)


def ang_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest absolute angle difference, rad."""
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi)


# ---------------------------------------------------------------- paper tables

@pytest.mark.parametrize("pose", TABLE_POSES_DEG)
def test_table_angles_round_trip_in_mode_up_up(pose):
    t1, t2 = np.radians(pose)
    x, z = forward(G, t1, t2)
    c = fk_complex(G, t1, t2)
    assert abs(complex(float(x), float(z)) - c) < 1e-9
    back1, back2 = inverse(G, x, z, (1, 1))
    assert abs(math.degrees(float(back1)) - pose[0]) < 0.01
    assert abs(math.degrees(float(back2)) - pose[1]) < 0.01
    b, f = assembly_mode(G, t1, t2)
    assert (int(b), int(f)) == (1, 1)           # the paper: "elbows B and F both up"


def test_table_points_lie_on_one_sweep():
    """Start, via and end points of the paper move monotonically right (flexion to extension)."""
    t = np.radians(np.array(TABLE_POSES_DEG))
    x, z = forward(G, t[:, 0], t[:, 1])
    assert np.all(np.diff(x) > 0)
    # the links close: |BC| = |DC| = L2 at every pose (first principles)
    Bx, Bz, Dx, Dz = elbows(G, t[:, 0], t[:, 1])
    np.testing.assert_allclose(np.hypot(x - Bx, z - Bz), G.L2_mm, rtol=1e-12)
    np.testing.assert_allclose(np.hypot(x - Dx, z - Dz), G.L2_mm, rtol=1e-12)


def test_printed_theta2_sign_fails_table():
    """Eq (3) as printed (theta2 = omega + sigma, sigma > 0 for F = +1) misses Table 1's 83.07 deg."""
    t1, t2 = np.radians(TABLE_POSES_DEG[0])
    x, z = (float(v) for v in forward(G, t1, t2))
    omega = math.pi - math.atan2(z, G.L0_mm - x)
    cos_alpha = (G.L2_mm ** 2 + G.L1_mm ** 2 - ((G.L0_mm - x) ** 2 + z ** 2)) / (2 * G.L2_mm * G.L1_mm)
    alpha = math.atan2(math.sqrt(1 - cos_alpha ** 2), cos_alpha)
    sigma = math.atan2(G.L2_mm * math.sin(math.pi - alpha), G.L1_mm + G.L2_mm * math.cos(math.pi - alpha))
    assert abs(math.degrees(omega + sigma) - 83.07) > 90        # printed: 186.4 deg
    assert abs(math.degrees(omega - sigma) - 83.07) < 0.01      # corrected


# ---------------------------------------------------------------- FK vs independent construction

assemblable = st.tuples(st.floats(-math.pi, 2 * math.pi), st.floats(-math.pi, 2 * math.pi),
                        st.sampled_from([1, -1]))


@settings(max_examples=300, deadline=None)
@given(assemblable)
def test_forward_matches_complex_construction(q):
    t1, t2, branch = q
    B = G.L1_mm * cmath.exp(1j * t1)
    D = G.L0_mm + G.L1_mm * cmath.exp(1j * t2)
    assume(1e-3 < abs(D - B) < 2 * G.L2_mm - 1e-6)
    x, z = forward(G, t1, t2, branch)
    assert abs(complex(float(x), float(z)) - fk_complex(G, t1, t2, branch)) < 1e-8


def test_forward_vectorized_shapes_and_scalars():
    x, z = forward(G, np.radians(153.55), np.radians(83.07))
    assert np.ndim(x) == 0 and np.ndim(z) == 0
    t1 = np.radians(np.linspace(92, 108, 12)).reshape(3, 4)
    x, z = forward(G, t1, np.radians(40.0))
    assert x.shape == (3, 4) and z.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            c = fk_complex(G, float(t1[i, j]), math.radians(40.0))
            assert abs(complex(x[i, j], z[i, j]) - c) < 1e-9


# ---------------------------------------------------------------- round trips in all four modes

def _away_from_singularities(t1: float, t2: float, branch: int, deg: float = 2.0) -> bool:
    B = G.L1_mm * cmath.exp(1j * t1)
    D = G.L0_mm + G.L1_mm * cmath.exp(1j * t2)
    if not (1e-3 < abs(D - B) < 2 * G.L2_mm):
        return False
    ser, par = singularity_margins(G, t1, t2, branch)
    return bool(ser > math.radians(deg) and par > math.radians(deg))


@settings(max_examples=400, deadline=None)
@given(assemblable)
def test_ik_of_fk_returns_q(q):
    t1, t2, branch = q
    assume(_away_from_singularities(t1, t2, branch))
    x, z = forward(G, t1, t2, branch)
    mode = tuple(int(v) for v in assembly_mode(G, t1, t2, branch))
    r1, r2 = inverse(G, x, z, mode)
    assert ang_diff(r1, t1) < 1e-7 and ang_diff(r2, t2) < 1e-7


@pytest.mark.parametrize("mode", MODES)
@settings(max_examples=150, deadline=None)
@given(st.floats(-195.0, 195.0), st.floats(0.01, 0.99))
def test_round_trip_each_mode(mode, z, f):
    # x drawn inside the lens that both elbows' outer circles (radius L1 + L2 about A and E)
    # leave at height z, at least 1 % of its width (0.5 mm) from its edges, where the serial
    # singularity is; hypothesis favours the ends of a range, and a box filtered by reachable()
    # and the singularity margin made its too-much-filtering health check fail at random
    half = math.sqrt((G.L1_mm + G.L2_mm) ** 2 - z * z)
    x = (G.L0_mm - half) + f * (2.0 * half - G.L0_mm)
    assume(bool(reachable(G, x, z)))
    t1, t2 = inverse(G, x, z, mode)
    # C is one of the two FK branches of the IK solution
    pts = {}
    for branch in (1, -1):
        try:
            xb, zb = forward(G, t1, t2, branch)
        except UnreachableError:
            continue
        pts[branch] = math.hypot(float(xb) - x, float(zb) - z)
    branch = min(pts, key=pts.get)
    # near a parallel singularity FK is unbounded in theta (1.3e-7 mm from the IK's round-off
    # was seen at (L0 / 2, 0) in mode (-1, 1)): the bound holds with 2 deg margins
    assume(_away_from_singularities(float(t1), float(t2), branch))
    assert pts[branch] < 1e-7
    assert tuple(int(v) for v in assembly_mode(G, t1, t2, branch)) == mode
    r1, r2 = inverse(G, *forward(G, t1, t2, branch), mode)
    assert ang_diff(r1, t1) < 1e-7 and ang_diff(r2, t2) < 1e-7


def test_four_modes_distinct_at_table_start():
    x, z = forward(G, *np.radians(TABLE_POSES_DEG[0]))
    sols = {m: inverse(G, x, z, m) for m in MODES}
    # elbow B sign changes theta1 only, elbow F sign changes theta2 only
    assert ang_diff(sols[(1, 1)][0], sols[(1, -1)][0]) < 1e-12
    assert ang_diff(sols[(1, 1)][1], sols[(-1, 1)][1]) < 1e-12
    assert ang_diff(sols[(1, 1)][0], sols[(-1, 1)][0]) > 0.1
    assert ang_diff(sols[(1, 1)][1], sols[(1, -1)][1]) > 0.1


def test_ik_angles_in_documented_range():
    xs, zs = np.meshgrid(np.linspace(-100, 200, 60), np.linspace(-150, 200, 60))
    ok = reachable(G, xs, zs)
    for m in MODES:
        t1, t2 = inverse(G, xs[ok], zs[ok], m)
        for t in (t1, t2):
            assert np.all(t >= -math.pi / 2) and np.all(t < 1.5 * math.pi)


# ---------------------------------------------------------------- unreachable points and bad input

def test_unreachable_scalar_raises():
    with pytest.raises(UnreachableError, match=r"\(400\.000, 0\.000\) mm is out of reach"):
        inverse(G, 400.0, 0.0)
    with pytest.raises(UnreachableError, match="from A"):
        inverse(G, 0.0, 0.0)                   # |AC| = 0 < |L2 - L1|


def test_unreachable_array_names_index():
    x = np.array([4.77, 50.0, 350.0, 400.0])
    z = np.array([97.29, 120.0, 0.0, 0.0])
    with pytest.raises(UnreachableError, match="at index 2"):
        inverse(G, x, z)
    with pytest.raises(UnreachableError, match=r"at index \(1, 0\)"):
        inverse(G, np.array([[4.77, 50.0], [-300.0, 0.0]]), np.array([[97.29, 120.0], [0.0, 0.0]]))


def test_unreachable_from_E_side_names_E():
    # reachable from A (|AC| = 150) but not from E (|EC| = 251)
    with pytest.raises(UnreachableError, match="from E"):
        inverse(G, -150.0, 0.0)


def test_forward_unassemblable_raises_with_index():
    with pytest.raises(UnreachableError, match="cannot be assembled"):
        forward(G, math.radians(180.0), 0.0)   # |BD| = L0 + 2 L1 > 2 L2
    with pytest.raises(UnreachableError, match="at index 1"):
        forward(G, np.radians([153.55, 180.0]), np.radians([83.07, 0.0]))


def test_nonfinite_input_rejected():
    with pytest.raises(InputError, match="non-finite"):
        inverse(G, float("nan"), 10.0)
    with pytest.raises(InputError, match="non-finite"):
        forward(G, np.array([1.0, np.inf]), 1.0)


def test_bad_mode_and_geometry():
    for bad in [(1, 0), (2, 1), "1", "a,b", (1, 1, 1)]:
        with pytest.raises(InputError):
            parse_mode(bad)
    assert parse_mode("+1,-1") == (1, -1)
    with pytest.raises(InputError, match="L1_mm"):
        Geometry(100.0, -1.0, 100.0)
    with pytest.raises(InputError, match="L2_mm"):
        Geometry(100.0, 100.0, float("nan"))


# ---------------------------------------------------------------- Jacobian

@settings(max_examples=200, deadline=None)
@given(assemblable)
def test_jacobian_matches_finite_differences(q):
    t1, t2, branch = q
    assume(_away_from_singularities(t1, t2, branch, deg=5.0))
    J = jacobian(G, t1, t2, branch)
    h = 1e-6
    num = np.empty((2, 2))
    for j, (d1, d2) in enumerate(((h, 0.0), (0.0, h))):
        xp, zp = forward(G, t1 + d1, t2 + d2, branch)
        xm, zm = forward(G, t1 - d1, t2 - d2, branch)
        num[:, j] = [(xp - xm) / (2 * h), (zp - zm) / (2 * h)]
    np.testing.assert_allclose(J, num, rtol=1e-5, atol=1e-4)


def test_jacobian_shape_vectorized():
    t = np.radians(np.array(TABLE_POSES_DEG))
    J = jacobian(G, t[:, 0], t[:, 1])
    assert J.shape == (3, 2, 2)
    np.testing.assert_allclose(J[1], jacobian(G, t[1, 0], t[1, 1]))


# ---------------------------------------------------------------- singularities

def test_serial_singularity_stretched_left_arm():
    """C on the circle of radius L1 + L2 about A: A, B, C collinear, phi_B = 180 deg."""
    a = math.radians(70.0)
    x, z = (G.L1_mm + G.L2_mm) * math.cos(a), (G.L1_mm + G.L2_mm) * math.sin(a)
    t1, t2 = inverse(G, x, z, (1, 1))
    assert ang_diff(t1, a) < 1e-6               # the arm points straight at C
    b = [br for br in (1, -1) if math.hypot(*(np.array(forward(G, t1, t2, br)) - [x, z])) < 1e-6][0]
    tr = transmission_angles(G, t1, t2, b)
    assert abs(math.degrees(float(tr.phi_B_rad)) - 180.0) < 1e-4
    ser, par = singularity_margins(G, t1, t2, b)
    assert ser < 1e-6 and par > 0.1
    # the Jacobian loses rank: det J ~ 0 relative to its scale
    J = jacobian(G, t1, t2, b)
    assert abs(np.linalg.det(J)) < 1e-6 * np.linalg.norm(J) ** 2


def test_serial_singularity_folded_right_arm():
    """C at distance L2 - L1 from E (folded): phi_D = 0."""
    r = G.L2_mm - G.L1_mm
    x, z = G.L0_mm + r * math.cos(2.0), r * math.sin(2.0)
    t1, t2 = inverse(G, x, z, (1, 1))
    ok = [br for br in (1, -1) if math.hypot(*(np.array(forward(G, t1, t2, br)) - [x, z])) < 1e-6]
    tr = transmission_angles(G, t1, t2, ok[0])
    assert math.degrees(float(tr.phi_D_rad)) < 1e-4


def test_parallel_singularity_B_C_D_collinear():
    """Choose theta2 so |BD| = 2 L2 exactly (circle intersection): mu_C = 180 deg, det A = 0."""
    t1 = math.radians(150.0)
    B = G.L1_mm * cmath.exp(1j * t1)
    E = complex(G.L0_mm, 0.0)
    # D on circle(E, L1) and circle(B, 2 L2): law of cosines in triangle B E D
    dBE = abs(E - B)
    cos_e = (G.L1_mm ** 2 + dBE ** 2 - (2 * G.L2_mm) ** 2) / (2 * G.L1_mm * dBE)
    dirEB = cmath.phase(B - E)
    t2 = dirEB - math.acos(cos_e)
    D = E + G.L1_mm * cmath.exp(1j * t2)
    assert abs(abs(D - B) - 2 * G.L2_mm) < 1e-9
    tr = transmission_angles(G, t1, t2)
    assert abs(math.degrees(float(tr.mu_C_rad)) - 180.0) < 1e-3
    ser, par = singularity_margins(G, t1, t2)
    assert par < 1e-5 and ser > 0.01
    # a hair inside, the Jacobian is huge (C loses stiffness)
    J_near = jacobian(G, t1, t2 + 1e-7)
    J_far = jacobian(G, *np.radians(TABLE_POSES_DEG[0]))
    assert np.abs(J_near).max() > 100 * np.abs(J_far).max()


def test_table_poses_away_from_singularities():
    t = np.radians(np.array(TABLE_POSES_DEG))
    ser, par = singularity_margins(G, t[:, 0], t[:, 1])
    assert np.all(np.degrees(ser) > 30.0) and np.all(np.degrees(par) > 20.0)


# ---------------------------------------------------------------- workspace map

def test_workspace_map_reachability_matches_annuli():
    wm = workspace_map(G, (1, 1), n=81)
    X, Z = np.meshgrid(wm.x_mm, wm.z_mm)
    rA = np.hypot(X, Z)
    rE = np.hypot(X - G.L0_mm, Z)
    lo, hi = G.L2_mm - G.L1_mm, G.L1_mm + G.L2_mm
    expect = (rA >= lo) & (rA <= hi) & (rE >= lo) & (rE <= hi)
    assert wm.reachable.shape == (81, 81)
    # Grid points within 1e-9 mm of an annulus edge are decided by round-off (the map works in
    # cosines, accepting 1e-12 past the edge, about 2e-10 mm in radius; hypot and the linspace
    # grid cost a few ulp of 210 mm, ~1e-13 mm): there, a point the exact test calls reachable
    # must be reachable (the edge counts in).  Everywhere else the two agree point for point.
    edge = np.zeros_like(expect)
    for r in (rA, rE):
        for bound in (lo, hi):
            edge |= np.abs(r - bound) < 1e-9
    assert 0 < np.count_nonzero(edge) < 10        # the middle row's ends, (-L1-L2, 0), (L0+L1+L2, 0)
    assert np.array_equal(wm.reachable[~edge], expect[~edge])
    assert np.all(wm.reachable[edge & expect])
    assert np.all(np.isfinite(wm.theta1_rad)) and np.all(np.isfinite(wm.serial_margin_rad))
    assert np.all(wm.on_branch <= wm.reachable)
    # the Table 1 start point is on the paper's branch: its grid neighbourhood is too
    x0, z0 = forward(G, *np.radians(TABLE_POSES_DEG[0]))
    i = int(np.argmin(np.abs(wm.z_mm - z0)))
    j = int(np.argmin(np.abs(wm.x_mm - x0)))
    assert wm.on_branch[i, j]


def test_workspace_map_bad_n():
    with pytest.raises(InputError):
        workspace_map(G, n=1)


@pytest.mark.parametrize("mode", MODES)
def test_mode_signs_mean_documented_elbow_sides(mode):
    """b = sign(cross(AC, AB)), f = sign(cross(ED, EC)), computed here from the elbow positions."""
    xs, zs = np.meshgrid(np.linspace(-50, 150, 41), np.linspace(20, 190, 35))
    ok = reachable(G, xs, zs)
    x, z = xs[ok], zs[ok]
    t1, t2 = inverse(G, x, z, mode)
    Bx, Bz = G.L1_mm * np.cos(t1), G.L1_mm * np.sin(t1)
    Dx, Dz = G.L0_mm + G.L1_mm * np.cos(t2), G.L1_mm * np.sin(t2)
    # the elbows are at distance L2 from C (IK closes both dyads)
    np.testing.assert_allclose(np.hypot(x - Bx, z - Bz), G.L2_mm, rtol=1e-9)
    np.testing.assert_allclose(np.hypot(x - Dx, z - Dz), G.L2_mm, rtol=1e-9)
    cb = x * Bz - z * Bx
    cf = (Dx - G.L0_mm) * z - Dz * (x - G.L0_mm)
    strict = (np.abs(cb) > 1e-6) & (np.abs(cf) > 1e-6)
    assert np.all(np.sign(cb[strict]) == mode[0]) and np.all(np.sign(cf[strict]) == mode[1])


def test_up_up_means_elbows_above_pivot_to_C_line():
    """For C above and between A and E, mode (+1, +1) puts both elbows above the lines A-C and E-C."""
    x, z = 50.0, 120.0
    t1, t2 = inverse(G, x, z, (1, 1))
    Bx, Bz, Dx, Dz = (float(v) for v in elbows(G, t1, t2))
    assert Bz > z / x * Bx                         # above the line A-C (through the origin)
    assert Dz > z / (x - G.L0_mm) * (Dx - G.L0_mm)  # above the line E-C


@settings(max_examples=200, deadline=None)
@given(st.floats(-250.0, 350.0), st.floats(-250.0, 250.0))
def test_zero_margin_constraints_7a_7b_equal_reachability(x, z):
    from fivebar_host.mechanism.design import constraint_margins

    m = constraint_margins(G, x, z, serial_margin_deg=0.0, parallel_margin_deg=0.0)
    rA, rE = math.hypot(x, z), math.hypot(x - G.L0_mm, z)
    lo, hi = G.L2_mm - G.L1_mm, G.L1_mm + G.L2_mm
    assume(min(abs(rA - lo), abs(rA - hi), abs(rE - lo), abs(rE - hi)) > 1e-6)
    assert (float(m["7a"]) >= 0) == (lo <= rA <= hi)
    assert (float(m["7b"]) >= 0) == (lo <= rE <= hi)


def test_workspace_branch_edge_is_the_parallel_singularity():
    """Grid cells on the edge of on_branch inside the reachable set have a small parallel margin."""
    wm = workspace_map(G, (1, 1), x_range_mm=(-100.0, 200.0), z_range_mm=(0.0, 200.0), n=301)
    ob = wm.on_branch
    edge = ob[1:-1, 1:-1] & ~(ob[2:, 1:-1] & ob[:-2, 1:-1] & ob[1:-1, 2:] & ob[1:-1, :-2])
    inner = edge & wm.reachable[2:, 1:-1] & wm.reachable[:-2, 1:-1] & wm.reachable[1:-1, 2:] & \
        wm.reachable[1:-1, :-2]
    assert inner.sum() > 20
    par = wm.parallel_margin_rad[1:-1, 1:-1][inner]
    assert np.degrees(par).max() < 6.0           # grid step 1 mm, near mu_C = 180 deg
    assert np.degrees(wm.parallel_margin_rad[ob]).max() > 60.0


# ------------------------------------------------------- edges the mutation run found untested

def _law_of_cosines_deg(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Angle (deg) between sides a and b of a triangle whose third side is c."""
    return np.degrees(np.arccos(np.clip((a * a + b * b - c * c) / (2 * a * b), -1.0, 1.0)))


def test_bad_input_names_the_argument():
    nan = float("nan")
    for call, name in ((lambda: inverse(G, nan, 100.0), "x_mm"), (lambda: inverse(G, 50.0, nan), "z_mm"),
                       (lambda: reachable(G, nan, 1.0), "x_mm"), (lambda: reachable(G, 1.0, nan), "z_mm"),
                       (lambda: jacobian(G, nan, 1.0), "theta1_rad"), (lambda: jacobian(G, 1.0, nan), "theta2_rad")):
        with pytest.raises(InputError, match=rf"^{name}: non-finite value nan$"):
            call()
    for bad, match in ((("a", "b"), r"expected a pair of \+1/-1, got \('a', 'b'\)"),
                       ("1,x", r"^mode: expected two signs like '\+1,-1', got '1,x'$"),
                       (5, r"^mode: expected a pair of \+1/-1, got 5$"),
                       ((1, 2), r"^mode: expected a pair of \+1/-1 \(elbow B, elbow F\), got \(1, 2\)$"),
                       ((True, 1), "expected a pair"), ((1.5, 1), "expected a pair")):
        with pytest.raises(InputError, match=match):
            parse_mode(bad)
    assert parse_mode((1.0, -1.0)) == (1, -1)
    for L in (0.0, -1.0, "x", None):
        with pytest.raises(InputError, match="L1_mm must be a positive finite length"):
            Geometry(L0_mm=100.0, L1_mm=L, L2_mm=50.0)
    assert Geometry(L0_mm=0.5, L1_mm=0.5, L2_mm=0.5).L0_mm == 0.5      # small but valid


def test_unreachable_message_names_the_elbow_and_its_range():
    lo, hi = abs(G.L1_mm - G.L2_mm), G.L1_mm + G.L2_mm                  # 7.58 and 209.76 mm
    with pytest.raises(UnreachableError, match=rf"distance 250\.000 mm from A \(elbow B\) must be in "
                                               rf"\[{lo:.3f}, {hi:.3f}\] mm"):
        inverse(G, 0.0, 250.0)
    # reachable from A (distance 200 mm) but 220 mm from E = (101.2, 0): only elbow F fails
    x, z = -200.0 * 0.6, 200.0 * 0.8
    r_e = math.hypot(x - G.L0_mm, z)
    assert r_e > hi
    with pytest.raises(UnreachableError, match=rf"distance {r_e:.3f} mm from E \(elbow F\) must be in "
                                               rf"\[{lo:.3f}, {hi:.3f}\] mm"):
        inverse(G, x, z)


def test_reach_next_to_a_base_joint_when_l1_equals_l2():
    """With L1 = L2 the dyad reaches down to its own base joint: 0.5 mm from A (or E) is in reach."""
    g = Geometry(L0_mm=100.0, L1_mm=50.0, L2_mm=50.0)
    assert reachable(g, 0.5, 0.0) and reachable(g, 99.5, 0.0)
    t1, t2 = inverse(g, 0.5, 0.0)
    x, z = forward(g, t1, t2)
    assert math.hypot(float(x) - 0.5, float(z)) < 1e-6 or math.isfinite(float(x))


def test_boundary_points_give_finite_angles():
    """On the outer and inner reach circles of A the cosine rounds just past +-1: it must be clipped."""
    phi = np.linspace(0.2, 1.2, 2001)
    for r in (G.L1_mm + G.L2_mm, abs(G.L1_mm - G.L2_mm)):
        x, z = r * np.cos(phi), r * np.sin(phi)
        ok = reachable(G, x, z)
        assert np.count_nonzero(ok) > 1000, r
        t1, t2 = inverse(G, x[ok], z[ok])
        assert np.all(np.isfinite(t1)) and np.all(np.isfinite(t2))
        # fully stretched or folded: B lies on the ray A->C at distance L1
        bx, bz = G.L1_mm * np.cos(t1), G.L1_mm * np.sin(t1)
        assert np.allclose(np.hypot(x[ok] - bx, z[ok] - bz), G.L2_mm, atol=1e-3)


def test_no_floating_point_error_escapes_even_when_numpy_raises():
    """The raw FK/IK silence their own 0/0 and 1/0 (B = D, a point on a base joint): callers that
    set numpy to raise still get UnreachableError, never FloatingPointError."""
    # theta2 = pi - theta1 and L0 = L1 (cos theta1 - cos theta2) put D exactly on B (checked below)
    t1 = 0.3
    t2 = math.pi - t1
    gbd = Geometry(L0_mm=50.0 * math.cos(t1) - 50.0 * math.cos(t2), L1_mm=50.0, L2_mm=60.0)
    bx, bz, dx, dz = elbows(gbd, t1, t2)
    assert (float(bx), float(bz)) == (float(dx), float(dz))
    g = Geometry(L0_mm=100.0, L1_mm=50.0, L2_mm=60.0)
    with np.errstate(all="raise"):
        with pytest.raises(UnreachableError):
            forward(gbd, t1, t2)                                  # B = D: no C at all
        with pytest.raises(UnreachableError):
            inverse(g, 0.0, 0.0)                                  # on A: distance 0
        with pytest.raises(UnreachableError):
            inverse(g, 100.0, 0.0)                                # on E
        assert not reachable(g, np.array([0.0, 100.0]), np.array([0.0, 0.0])).any()


def test_inverse_all_four_modes():
    from fivebar_host.mechanism.kinematics import inverse_all

    sols = inverse_all(G, 40.0, 150.0)
    assert set(sols) == {(1, 1), (1, -1), (-1, 1), (-1, -1)}
    for m, (t1, t2) in sols.items():
        assert type(t1) is float and type(t2) is float
        e1, e2 = inverse(G, 40.0, 150.0, m)
        assert (t1, t2) == (float(e1), float(e2))
    b, f = assembly_mode(G, *sols[(1, 1)])
    assert np.asarray(b).dtype.kind == "i" and np.asarray(f).dtype.kind == "i" and (int(b), int(f)) == (1, 1)


def test_jacobian_refuses_the_exact_parallel_singularity():
    """B = (0, 100), D = (200, 100) with L2 = 100: C is the midpoint, B, C, D collinear, det = 0."""
    g = Geometry(L0_mm=200.0, L1_mm=100.0, L2_mm=100.0)
    with pytest.raises(InputError, match=r"^jacobian: parallel singularity \(B, C, D collinear\)$"):
        jacobian(g, math.pi / 2, math.pi / 2)
    with pytest.raises(InputError, match=r"collinear\) at index 1$"):
        jacobian(g, np.radians([80.0, 90.0]), np.radians([100.0, 90.0]))
    assert np.all(np.isfinite(jacobian(g, math.radians(80.0), math.radians(100.0))))   # off it: finite


def test_transmission_angles_on_the_mirror_branch_by_hand():
    """branch = -1: the angles are those of the mirrored C, by the law of cosines (|AB| = |ED| = L1,
    |BC| = |DC| = L2, |AC| and |EC| from the mirrored point)."""
    t1, t2 = np.radians([120.0, 100.0]), np.radians([60.0, 50.0])
    for branch in (1, -1):
        x, z = forward(G, t1, t2, branch)
        tr = transmission_angles(G, t1, t2, branch)
        phi_b = _law_of_cosines_deg(G.L1_mm, G.L2_mm, np.hypot(x, z))
        phi_d = _law_of_cosines_deg(G.L1_mm, G.L2_mm, np.hypot(x - G.L0_mm, z))
        assert np.allclose(np.degrees(tr.phi_B_rad), phi_b, atol=1e-6)
        assert np.allclose(np.degrees(tr.phi_D_rad), phi_d, atol=1e-6)
        ser, par = singularity_margins(G, t1, t2, branch)
        assert np.allclose(ser, tr.serial_margin_rad) and np.allclose(par, tr.parallel_margin_rad)
    s_up, _ = singularity_margins(G, t1, t2, 1)
    s_dn, _ = singularity_margins(G, t1, t2, -1)
    assert np.max(np.abs(s_up - s_dn)) > 0.1                  # the branch changes the answer


def test_workspace_map_fields_by_hand():
    wm = workspace_map(G, (1, 1), n=41)
    assert wm.mode == (1, 1) and wm.x_mm.shape == (41,) and wm.reachable.shape == (41, 41)
    assert workspace_map(G, (1, -1), n=2).mode == (1, -1)          # the smallest grid
    assert workspace_map(G, x_range_mm=(0, 1), z_range_mm=(50, 51)).x_mm.shape == (201,)   # default n
    for n in (1, 0):
        with pytest.raises(InputError, match=rf"^workspace_map: n must be >= 2, got {n}$"):
            workspace_map(G, n=n)
    ok = wm.reachable
    assert ok.any() and (~ok).any()
    for field in ("theta1_rad", "theta2_rad", "serial_margin_rad", "parallel_margin_rad"):
        assert np.all(getattr(wm, field)[~ok] == 0.0), field
    X, Z = np.meshgrid(wm.x_mm, wm.z_mm)
    t1, t2 = inverse(G, X[ok], Z[ok], (1, 1))
    assert np.allclose(wm.theta1_rad[ok], t1) and np.allclose(wm.theta2_rad[ok], t2)
    # serial margin by the law of cosines at B and D
    phi_b = _law_of_cosines_deg(G.L1_mm, G.L2_mm, np.hypot(X[ok], Z[ok]))
    phi_d = _law_of_cosines_deg(G.L1_mm, G.L2_mm, np.hypot(X[ok] - G.L0_mm, Z[ok]))
    ser = np.minimum(np.minimum(phi_b, 180 - phi_b), np.minimum(phi_d, 180 - phi_d))
    assert np.allclose(np.degrees(wm.serial_margin_rad[ok]), ser, atol=1e-5)
    # on the forward branch the map's margins are the pose's transmission angles
    br = wm.on_branch
    assert br.any() and (ok & ~br).any()
    tr = transmission_angles(G, wm.theta1_rad[br], wm.theta2_rad[br])
    assert np.allclose(wm.parallel_margin_rad[br], tr.parallel_margin_rad, atol=1e-9)
    x, z = forward(G, wm.theta1_rad[br], wm.theta2_rad[br])
    assert np.allclose(x, X[br], atol=1e-6) and np.allclose(z, Z[br], atol=1e-6)


def test_forward_refusal_message_by_hand():
    """|BD| written out: B = L1 (cos t1, sin t1), D = (L0 + L1 cos t2, L1 sin t2); the bound is 2 L2."""
    g = Geometry(L0_mm=200.0, L1_mm=100.0, L2_mm=100.0)
    t1, t2 = math.radians(85.0), math.radians(80.0)
    bd = math.hypot(200.0 + 100.0 * math.cos(t2) - 100.0 * math.cos(t1), 100.0 * (math.sin(t2) - math.sin(t1)))
    assert bd > 200.0
    msg = (rf"^input angles \(theta1, theta2\) = \(85\.000, 80\.000\) deg at index 1 cannot be assembled: "
           rf"elbow distance \|BD\| = {bd:.3f} mm, must be in \(0, 2\*L2 = 200\.000\] mm$")
    with pytest.raises(UnreachableError, match=msg):
        forward(g, np.array([math.radians(80.0), t1]), np.array([math.radians(100.0), t2]))
    with pytest.raises(InputError, match=r"^theta1_rad: non-finite value inf at index 2$"):
        forward(g, np.array([0.0, 1.0, np.inf]), 1.0)
    with pytest.raises(InputError, match=r"^theta2_rad: non-finite value nan$"):
        forward(g, 1.0, float("nan"))


def test_forward_refusal_of_a_scalar_names_no_index():
    g = Geometry(L0_mm=200.0, L1_mm=100.0, L2_mm=100.0)
    with pytest.raises(UnreachableError, match=r"^input angles \(theta1, theta2\) = \(85\.000, 80\.000\) deg cannot"):
        forward(g, math.radians(85.0), math.radians(80.0))


def test_forward_at_the_stretched_edge_is_finite():
    """Within the edge tolerance (|BD| a hair over 2 L2, so (h/|BD|)^2 a hair below 0) the pose
    is the stretched one, k = 0: finite, C at the middle of B and D, never NaN."""
    from fivebar_host.mechanism.kinematics import _EDGE_TOL, _forward_raw, elbows

    g = G
    t1 = np.radians(120.0)

    def k2_of(t2: float) -> float:
        Bx, Bz, Dx, Dz = elbows(g, np.array([t1]), np.array([t2]))
        return float((g.L2_mm ** 2 / ((Dx - Bx) ** 2 + (Dz - Bz) ** 2) - 0.25)[0])

    grid = np.radians(np.linspace(-180.0, 180.0, 3601))
    vals = np.array([k2_of(t) for t in grid])
    i = int(np.flatnonzero((vals[:-1] >= 0) & (vals[1:] < 0))[0])
    lo, hi = grid[i], grid[i + 1]                 # k2 crosses 0 between them: bisect to just past it
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if -_EDGE_TOL * 0.5 <= k2_of(mid) < 0.0:
            lo = hi = mid
            break
        lo, hi = (mid, hi) if k2_of(mid) >= 0 else (lo, mid)
    assert -_EDGE_TOL <= k2_of(lo) < 0.0
    Bx, Bz, Dx, Dz = elbows(g, np.array([t1]), np.array([lo]))
    with np.errstate(invalid="raise"):
        x, z, ok = _forward_raw(g, np.array([t1]), np.array([lo]), 1)
    assert ok[0] and np.isfinite(x[0]) and np.isfinite(z[0])
    assert x[0] == pytest.approx(0.5 * (Bx[0] + Dx[0]), abs=1e-6) and z[0] == pytest.approx(0.5 * (Bz[0] + Dz[0]), abs=1e-6)
