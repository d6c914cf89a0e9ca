"""The projection of poses onto a reference, on plain arrays: exact cases and s that never jumps."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from lattune_core.io.projection import GeometryError, path_geometry, project, wrap

UTM = (691_234.5, 5_334_567.25)  # an east/north pair of the size UTM coordinates have


def circle(radius: float, arc: float, spacing: float, centre=(0.0, 0.0)):
    phi = np.arange(0.0, arc, spacing / radius)
    return centre[0] + radius * np.sin(phi), centre[1] - radius * np.cos(phi) + radius


def test_straight_line_gives_offset_heading_and_s() -> None:
    x = UTM[0] + np.arange(0.0, 101.0, 5.0)
    path = path_geometry(x, np.full_like(x, UTM[1]))
    assert path.length == pytest.approx(100.0, abs=1e-9)
    np.testing.assert_allclose(path.theta, 0.0, atol=1e-12)
    np.testing.assert_allclose(path.kappa, 0.0, atol=1e-12)
    px = UTM[0] + np.array([10.0, 20.0, 30.25])
    py = UTM[1] + np.array([1.5, -0.75, 0.0])
    got = project(path, px, py, np.array([0.1, -0.2, 0.0]))
    np.testing.assert_allclose(got.s, [10.0, 20.0, 30.25], atol=1e-9)
    np.testing.assert_allclose(got.d, [1.5, -0.75, 0.0], atol=1e-9)  # left positive
    np.testing.assert_allclose(got.heading_error, [0.1, -0.2, 0.0], atol=1e-12)
    assert not got.beyond.any()


def test_circle_gives_exact_offset_and_curvature() -> None:
    radius = 50.0
    x, y = circle(radius, 1.5 * np.pi, 1.0, UTM)
    path = path_geometry(x, y)
    assert path.length == pytest.approx(radius * (len(x) - 1) / radius * 1.0, rel=1e-3)
    inner = slice(len(path.s) // 10, -len(path.s) // 10)  # the spline's ends aside
    np.testing.assert_allclose(path.kappa[inner], 1 / radius, rtol=1e-4)
    # Poses 1.25 m inside (left of a left turn) and 0.5 m outside, heading along the circle.
    phi = np.linspace(0.3, 4.0, 40)
    for offset in (1.25, -0.5):
        r = radius - offset
        px = UTM[0] + r * np.sin(phi)
        py = UTM[1] + radius - r * np.cos(phi)
        got = project(path, px, py, phi + 0.01)
        np.testing.assert_allclose(got.d, offset, atol=1e-5)
        np.testing.assert_allclose(got.s, radius * phi, atol=1e-4)
        np.testing.assert_allclose(got.heading_error, 0.01, atol=1e-6)
        np.testing.assert_allclose(np.interp(got.s, path.s, path.kappa), 1 / radius, rtol=1e-4)


def test_poses_beyond_either_end_are_reported() -> None:
    x = np.arange(0.0, 51.0, 1.0)
    path = path_geometry(x, np.zeros_like(x))
    got = project(path, np.array([-3.0, -1.0, 0.5, 25.0, 49.5, 52.0]), np.zeros(6), np.zeros(6))
    np.testing.assert_array_equal(got.beyond, [-1, -1, 0, 0, 0, 1])
    np.testing.assert_allclose(got.s, [-3.0, -1.0, 0.5, 25.0, 49.5, 52.0], atol=1e-9)


def test_a_pose_where_the_path_ends_is_on_it_at_its_end() -> None:
    """On a curve a pose offset from the end point lies past the end chord by d·κ·ℓ/2, and
    past the end's normal by its noise: within half a resampling step it is at the end (as
    the lattune layout keeps s equal to the end); farther on it is beyond."""
    radius = 60.0
    path = path_geometry(*circle(radius, 1.5, 1.0, centre=UTM))
    phi = path.length / radius
    ahead = np.array([0.0, 0.0, 0.0, 0.04, 0.1])  # along the end's tangent, m
    offset = np.array([3.5, -3.5, 0.0, 1.0, 1.0])  # left of the path (inside the left curve)
    r = radius - offset
    px = UTM[0] + r * np.sin(phi) + ahead * np.cos(phi)
    py = UTM[1] + radius - r * np.cos(phi) + ahead * np.sin(phi)
    got = project(path, px, py, np.full(5, phi))
    np.testing.assert_array_equal(got.beyond, [0, 0, 0, 0, 1])
    assert np.all(got.s[:4] <= path.length)  # the natural spline's end turns by a few mrad
    np.testing.assert_allclose(got.s[:4], path.length, rtol=0, atol=0.03)
    np.testing.assert_allclose(got.d[:3], offset[:3], atol=2e-3)


def test_duplicate_points_are_dropped_and_degenerate_paths_refused() -> None:
    x = np.repeat(np.arange(0.0, 20.0, 2.0), 3)
    path = path_geometry(x, np.zeros_like(x))
    assert path.length == pytest.approx(18.0)
    with pytest.raises(GeometryError, match=r"has 1 distinct point\(s\) of 4; a reference needs"):
        path_geometry(np.ones(4), np.ones(4))
    with pytest.raises(GeometryError, match="has 2 distinct point"):
        path_geometry(np.array([0.0, 1.0, 1.0]), np.zeros(3))
    with pytest.raises(GeometryError, match="not finite"):
        path_geometry(np.array([0.0, np.nan, 2.0]), np.zeros(3))


def _drive_along(path_x, path_y, spacing: float, offset: float):
    """Poses every ``spacing`` m along a path, ``offset`` m to its left, with its heading."""
    path = path_geometry(path_x, path_y)
    s = np.arange(0.5, path.length - 0.5, spacing)
    x = np.interp(s, path.s, path.x) + path.origin[0]
    y = np.interp(s, path.s, path.y) + path.origin[1]
    theta = np.interp(s, path.s, path.theta)
    return path, s, x - offset * np.sin(theta), y + offset * np.cos(theta), theta


def test_closed_track_overlapping_its_start_never_jumps(shared_data: Path) -> None:
    track = np.loadtxt(shared_data / "racetracks" / "tracks" / "Monza.csv", delimiter=",")
    # The centre line goes round once and on over its first 300 m again.
    lap = np.hypot(*np.diff(track[:, :2], axis=0).T)
    again = int(np.searchsorted(np.cumsum(lap), 300.0))
    xy = np.vstack([track[:, :2], track[: again + 1, :2]]) + UTM
    path, s, x, y, yaw = _drive_along(xy[:, 0], xy[:, 1], 2.0, 0.4)
    got = project(path, x, y, yaw)
    assert np.all(np.diff(got.s) > 0)
    np.testing.assert_allclose(got.s, s, atol=0.05)
    np.testing.assert_allclose(got.d, 0.4, atol=0.02)
    assert not got.recovered.any()


def test_route_crossing_itself_never_jumps() -> None:
    # A figure eight: the route crosses itself at the origin, at right angles.
    phi = np.linspace(0.0, 2 * np.pi, 400)
    xy = np.column_stack([100 * np.sin(phi), 60 * np.sin(2 * phi)]) + UTM
    path, s, x, y, yaw = _drive_along(xy[:, 0], xy[:, 1], 1.0, -0.3)
    got = project(path, x, y, yaw)
    assert np.all(np.diff(got.s) > 0)
    np.testing.assert_allclose(got.s, s, atol=0.05)
    np.testing.assert_allclose(got.d, -0.3, atol=0.02)


def test_a_lost_match_is_found_again_by_a_global_search() -> None:
    # Out 200 m, a U-turn of radius 15 m, back 200 m: a pose that jumps across to the
    # way back is beyond the continuity window, so a global search finds it.
    phi = np.linspace(0.0, np.pi, 60)[1:-1]
    x = np.concatenate([np.arange(0.0, 201.0), 200 + 15 * np.sin(phi), np.arange(200.0, -1, -1)])
    y = np.concatenate([np.zeros(201), 15 - 15 * np.cos(phi), np.full(201, 30.0)])
    path = path_geometry(x, y)
    got = project(
        path,
        np.array([99.0, 100.0, 100.0, 99.0]),
        np.array([0, 0, 30.0, 30.0]),
        np.array([0.0, 0.0, np.pi, np.pi]),
    )
    back = path.length - 100.0
    np.testing.assert_allclose(got.s, [99.0, 100.0, back, back + 1], atol=0.01)
    np.testing.assert_array_equal(got.recovered, [False, False, True, False])


def _loop_in_python(path, x, y, yaw, recover_m=10.0):
    """s, d and side per pose as project() computed them before its loop was compiled:
    NumPy over each window, the foot point in Python floats (the oracle)."""
    from lattune_core.io.projection import END_TOLERANCE_M, HEADING_GATE, WINDOW_M, _global

    def foot(i, px, py):
        n, best = len(path.s), None
        for j in (i - 1, i):
            if j < 0 or j + 1 >= n:
                continue
            ax, ay = float(path.x[j]), float(path.y[j])
            ex, ey = float(path.x[j + 1]) - ax, float(path.y[j + 1]) - ay
            s0, seg = float(path.s[j]), float(path.s[j + 1] - path.s[j])
            chord = math.hypot(ex, ey)
            t = ((px - ax) * ex + (py - ay) * ey) / (chord * chord)
            side = -1 if t < 0 and j == 0 else 1 if t > 1 and j + 1 == n - 1 else 0
            if side:  # at the end unless ahead of the end's normal by END_TOLERANCE_M
                b = j + 1 if side > 0 else j
                theta_b = float(path.theta[b])
                along = (px - float(path.x[b])) * math.cos(theta_b)
                along += (py - float(path.y[b])) * math.sin(theta_b)
                side = side if side * along > END_TOLERANCE_M else 0
            if side:
                signed = (ex * (py - ay) - ey * (px - ax)) / chord
                dist = abs(signed) + abs(t - min(max(t, 0.0), 1.0)) * chord
            else:
                kappa = float(path.kappa[j] + path.kappa[j + 1]) / 2
                theta0, turn = float(path.theta[j]), float(path.theta[j + 1] - path.theta[j])
                for _ in range(3):
                    t = min(max(t, 0.0), 1.0)
                    bulge = -kappa * t * (1 - t) * seg * seg / 2
                    cx, cy = ax + t * ex - bulge * ey / chord, ay + t * ey + bulge * ex / chord
                    tx, ty = math.cos(theta0 + t * turn), math.sin(theta0 + t * turn)
                    t += ((px - cx) * tx + (py - cy) * ty) / seg
                t = min(max(t, 0.0), 1.0)
                signed, dist = tx * (py - cy) - ty * (px - cx), math.hypot(px - cx, py - cy)
            if best is None or dist < best[0]:
                best = (dist, s0 + t * seg, signed, side)
        return best[1:]

    px, py = x - path.origin[0], y - path.origin[1]
    step, i, out = float(path.s[1] - path.s[0]), -1, []
    for k in range(len(px)):
        if i < 0:
            i = _global(path, px[k], py[k], yaw[k])
        else:
            half = int((WINDOW_M + 2 * math.hypot(px[k] - px[k - 1], py[k] - py[k - 1])) / step) + 1
            lo, hi = max(i - half, 0), min(i + half + 1, len(path.s))
            dist = np.hypot(path.x[lo:hi] - px[k], path.y[lo:hi] - py[k])
            dist[np.abs(wrap(path.theta[lo:hi] - yaw[k])) > HEADING_GATE] = np.inf
            j = int(dist.argmin())
            i = _global(path, px[k], py[k], yaw[k]) if dist[j] > recover_m else lo + j
        out.append(foot(i, float(px[k]), float(py[k])))
    return np.array(out).T


def test_the_compiled_loop_is_the_python_loop_it_replaced() -> None:
    """project()'s compiled per-pose loop against the NumPy and Python loop it replaced, to
    1e-12: noisy poses along three quarters of a figure eight (crossing itself), from
    before its start to past its end, two of them turned round, which only a global
    search finds again."""
    rng = np.random.default_rng(5)
    phi = np.linspace(0.0, 1.5 * np.pi, 300)
    xy = np.column_stack([100 * np.sin(phi), 60 * np.sin(2 * phi)]) + UTM
    path, _, x, y, yaw = _drive_along(xy[:, 0], xy[:, 1], 0.7, -0.3)
    x, y = x + rng.normal(0, 0.2, len(x)), y + rng.normal(0, 0.2, len(y))
    yaw[[200, 500]] += np.pi
    ends = [-8.0, 3.0]  # m along the first and last heading
    x = np.concatenate([[x[0]], x, [x[-1]]]) + np.r_[ends[0], 0 * x, ends[1]] * np.cos(
        np.r_[yaw[0], 0 * x, yaw[-1]]
    )
    y = np.concatenate([[y[0]], y, [y[-1]]]) + np.r_[ends[0], 0 * y, ends[1]] * np.sin(
        np.r_[yaw[0], 0 * y, yaw[-1]]
    )
    yaw = np.concatenate([[yaw[0]], yaw, [yaw[-1]]])
    got = project(path, x, y, yaw)
    assert got.recovered.sum() >= 2 and got.beyond[0] == -1 and got.beyond[-1] == 1
    s, d, side = _loop_in_python(path, x, y, yaw)
    np.testing.assert_allclose(got.s, s, rtol=0, atol=1e-12 * path.length)
    np.testing.assert_allclose(got.d, d, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got.beyond, side)


def test_wrap() -> None:
    np.testing.assert_allclose(
        wrap(np.array([3 * np.pi, -3.5 * np.pi, 0.5])), [-np.pi, 0.5 * np.pi, 0.5]
    )


def test_a_long_route_in_blocks_is_the_route_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """Five laps of a spiral (16 blocks of 2048 points): heading unwrapped across every
    block seam, and each column as computed in one block."""
    from lattune_core.io import projection

    t = np.linspace(0.0, 10 * np.pi, 4000)
    x, y = 6.9e5 + 100.0 * np.cos(t), 5.3e6 + 100.0 * np.sin(t) + 2.0 * t
    monkeypatch.setattr(projection, "_BLOCK", 1 << 20)
    whole = path_geometry(x, y)
    monkeypatch.setattr(projection, "_BLOCK", 1 << 11)
    blocks = path_geometry(x, y)
    assert len(blocks.s) == len(whole.s) > 15 * (1 << 11)
    for name in ("s", "x", "y", "theta", "kappa"):
        np.testing.assert_allclose(getattr(blocks, name), getattr(whole, name), rtol=0, atol=1e-9)
    assert np.all(np.diff(blocks.theta) > 0)  # counter-clockwise throughout: no 2π seam
    assert blocks.theta[-1] - blocks.theta[0] == pytest.approx(10 * np.pi, abs=0.05)
