"""core/geometry.py: angle wrap (-π, π], unwrap, rotation, bearing, NED <-> WGS84."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core.geometry import bearing, geodetic_to_ned, ned_to_geodetic, rot, unwrap, wrap_angle

PI = math.pi


@pytest.mark.parametrize(
    "a, w",
    [
        (0.0, 0.0),
        (PI, PI),  # the interval is closed at +π
        (-PI, PI),  # ... and open at -π: -π maps to +π
        (3 * PI, PI),
        (-3 * PI, PI),
        (2 * PI, 0.0),
        (1.5 * PI, -0.5 * PI),  # 270° = -90°
        (-1.5 * PI, 0.5 * PI),
        (0.1, 0.1),
    ],
)
def test_wrap_angle_values(a, w):
    assert wrap_angle(a) == pytest.approx(w, abs=1e-12)
    assert isinstance(wrap_angle(a), float)


def test_wrap_angle_array():
    a = np.array([-PI, PI, 3 * PI, -0.5, 7.0])
    w = wrap_angle(a)
    assert w.shape == a.shape
    np.testing.assert_allclose(w, [PI, PI, PI, -0.5, 7.0 - 2 * PI], atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e4, 1e4))
def test_wrap_angle_range_and_equivalence(a):
    w = wrap_angle(a)
    assert -PI < w <= PI
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)
    wa = wrap_angle(np.array([a]))[0]
    assert -PI < wa <= PI
    assert abs(wrap_angle(wa - w)) < 1e-9


def test_unwrap():
    # 179° then -179°: continuous value is 181°
    assert unwrap(math.radians(179), math.radians(-179)) == pytest.approx(math.radians(181))
    assert unwrap(10.0, 10.0 + 2 * PI + 0.1) == pytest.approx(10.1)
    np.testing.assert_allclose(unwrap(np.array([3.1, -3.1]), np.array([-3.1, 3.1])), [3.1 + (2 * PI - 6.2), -3.1 - (2 * PI - 6.2)])


def test_rot_is_J_psi_block():
    # ψ = 90°: surge (forward) points east, sway (starboard) points south
    r = rot(PI / 2)
    np.testing.assert_allclose(r @ [1.0, 0.0], [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(r @ [0.0, 1.0], [-1.0, 0.0], atol=1e-12)
    rs = rot(np.array([0.0, PI / 2, PI]))
    assert rs.shape == (3, 2, 2)
    np.testing.assert_allclose(rs[2] @ [1.0, 0.0], [-1.0, 0.0], atol=1e-12)


def test_bearing():
    assert bearing(1.0, 0.0) == 0.0  # north
    assert bearing(0.0, 1.0) == pytest.approx(PI / 2)  # east: clockwise positive
    assert bearing(-1.0, 0.0) == pytest.approx(PI)
    assert bearing(0.0, -1.0) == pytest.approx(-PI / 2)
    np.testing.assert_allclose(bearing(np.array([1.0, 0.0]), np.array([1.0, -2.0])), [PI / 4, -PI / 2])


def test_geodesy_round_trip_and_signs():
    origin = (22.3, 114.2, 5.0)
    x, y = geodetic_to_ned(22.3, 114.2, origin)
    assert abs(x) < 1e-6 and abs(y) < 1e-6
    # 0.01° of latitude ≈ 1,107 m north at 22°; 0.01° of longitude ≈ 1,030 m east (cos 22.3° · 1,113 m)
    x, y = geodetic_to_ned(22.31, 114.2, origin)
    assert x == pytest.approx(1107.0, rel=5e-3) and abs(y) < 1e-3
    x, y = geodetic_to_ned(22.3, 114.21, origin)
    assert y == pytest.approx(1030.0, rel=5e-3) and abs(x) < 0.2
    for xn, ye in [(1000.0, -500.0), (-3000.0, 2500.0), (0.0, 0.0)]:
        lat, lon = ned_to_geodetic(xn, ye, origin)
        x2, y2 = geodetic_to_ned(lat, lon, origin)
        assert x2 == pytest.approx(xn, abs=0.05) and y2 == pytest.approx(ye, abs=0.05)
    lat, lon = ned_to_geodetic(np.array([0.0, 100.0]), np.array([0.0, 0.0]), origin)
    assert lat.shape == (2,) and lat[1] > lat[0]
