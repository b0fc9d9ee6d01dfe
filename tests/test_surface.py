"""The local surface fit against known surfaces, with the paper's contact noise (3 mm per axis,
sim/sensing.py SensorNoise.contact_position) and with the filtered cloud's (~0.5 mm)."""

from __future__ import annotations

import numpy as np
import pytest

from handctl.errors import InputError
from handctl.planning.surface import fit_local_surface

R = 0.025  # [m]


def _unit(rng, n):
    x = rng.normal(size=(n, 3))
    return x / np.linalg.norm(x, axis=1)[:, None]


def sphere(rng, n):
    return R * _unit(rng, n)


def ellipsoid(rng, n, axes=(R, R, 0.03)):
    return _unit(rng, n) * axes  # not uniform on the surface; dense enough everywhere


def cylinder(rng, n, length=0.06):
    a = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(-length / 2, length / 2, n)
    return np.column_stack([R * np.cos(a), R * np.sin(a), z])


# (surface, query point, outward normal there, principal curvatures there [1/m], ascending)
CASES = {
    "sphere": (sphere, np.array([0.0, 0.0, R]), np.array([0, 0, 1.0]), (1 / R, 1 / R)),
    # on the equator of the 25 x 25 x 30 mm ellipsoid: a/c^2 along z, 1/a along y
    "ellipsoid": (ellipsoid, np.array([R, 0.0, 0.0]), np.array([1.0, 0, 0]), (R / 0.03**2, 1 / R)),
    "cylinder": (cylinder, np.array([0.0, R, 0.0]), np.array([0, 1.0, 0]), (0.0, 1 / R)),
}


def _fit(case, sigma, n, radius, seed):
    rng = np.random.default_rng(seed)
    surface, q, normal, _ = CASES[case]
    cloud = surface(rng, n) + rng.normal(0.0, sigma, (n, 3))
    patch = fit_local_surface(cloud, q, radius, outward=normal)
    foot = patch.project(q[None])[0]
    n_fit = patch.normal(patch.local(foot[None])[:, :2])[0]
    return patch, foot, n_fit


@pytest.mark.parametrize("case", sorted(CASES))
def test_fit_with_the_papers_raw_noise_finds_the_surface_and_its_normal(case):
    # 3 mm per axis on every sample, a dense cloud (the gait records thousands of contacts)
    _, q, normal, (k_small, k_large) = CASES[case]
    for seed in range(3):
        patch, foot, n_fit = _fit(case, 0.003, 40000, 0.015, seed)
        # the foot lies within 1 mm of the true point (noise pushes a convex cloud outwards
        # by about sigma^2 / R = 0.36 mm), the normal within 3 degrees
        assert np.linalg.norm(foot - q) < 1e-3, (case, seed)
        assert np.degrees(np.arccos(min(1.0, n_fit @ normal))) < 3.0, (case, seed)
        # the curvatures are attenuated by the noise in the tangent coordinates (errors in the
        # variables) but keep their shape: convex, and the cylinder flat along its axis
        k = patch.curvatures()
        assert k[1] > 0.5 * k_large and k[1] < 1.2 * k_large, (case, k)
        if k_small == 0.0:
            assert abs(k[0]) < 0.15 * k_large, (case, k)
        else:
            assert k[0] > 0.4 * k_small, (case, k)


@pytest.mark.parametrize("case", sorted(CASES))
def test_fit_of_the_filtered_cloud_recovers_the_curvatures(case):
    # the cloud the gait records is the filtered contact in the tracked object frame: its
    # noise is about the tracker's 0.5 mm; a few hundred points in a 1 cm patch
    _, q, normal, (k_small, k_large) = CASES[case]
    for seed in range(3):
        patch, foot, n_fit = _fit(case, 0.0005, 8000, 0.01, seed)
        assert np.linalg.norm(foot - q) < 2.5e-4
        assert np.degrees(np.arccos(min(1.0, n_fit @ normal))) < 2.0
        k = patch.curvatures()
        assert k[1] == pytest.approx(k_large, rel=0.2), (case, k)
        assert k[0] == pytest.approx(k_small, abs=0.2 * k_large), (case, k)
        assert patch.rms < 1e-3
        if case == "sphere":  # the fitted surface 4 mm from the query lies on the sphere
            p = patch.point(np.array([[0.004, 0.0], [0.0, -0.004]]))
            np.testing.assert_allclose(np.linalg.norm(p, axis=1), R, atol=3e-4)


def test_normal_follows_the_outward_hint_and_small_neighbourhoods_are_refused():
    rng = np.random.default_rng(0)
    cloud = sphere(rng, 5000)
    q = np.array([0.0, 0.0, R])
    up = fit_local_surface(cloud, q, 0.01, outward=np.array([0, 0, 1.0]))
    assert up.R[:, 2] @ np.array([0, 0, 1.0]) > 0.99
    assert np.all(up.curvatures() > 0)
    with pytest.raises(InputError, match="points within"):
        fit_local_surface(cloud[:5], q, 0.01)
    with pytest.raises(InputError, match="radius"):
        fit_local_surface(cloud, q, -1.0)
    with pytest.raises(InputError, match="shape"):
        fit_local_surface(cloud[:, :2], q, 0.01)


def test_a_fingers_path_is_fitted_as_the_surface_across_it_too():
    # the cloud near a finger is the path it slid along: a 12 mm arc of a great circle with the
    # filtered noise, which spans one direction only. With the measured normal as the frame
    # (5 degrees off) and the curvature of a sphere fitted to the whole cloud as the prior, the
    # surface 4 mm across the path lies on the sphere and its normal there is the sphere's
    rng = np.random.default_rng(4)
    a = rng.uniform(-0.24, 0.24, 600)  # +-6 mm of arc at R
    path = R * np.column_stack([np.sin(a), np.zeros_like(a), np.cos(a)])
    path += rng.normal(0.0, 0.0003, path.shape)
    q = np.array([0.0, 0.0, R])
    tilt = np.deg2rad(5.0)
    measured = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    flat = fit_local_surface(path, q, 0.012, outward=measured, regularised=True)
    bent = fit_local_surface(
        path, q, 0.012, outward=measured, regularised=True, prior_curvature=1 / R
    )
    for patch, tol_mm, tol_deg in ((flat, 0.5, 13.0), (bent, 0.15, 3.0)):
        across = patch.local(np.array([[0.0, 0.004, R], [0.0, -0.004, R]]))[:, :2]
        p = patch.point(across)
        n = patch.normal(across)
        radial = p / np.linalg.norm(p, axis=1)[:, None]
        assert np.all(np.abs(np.linalg.norm(p, axis=1) - R) < tol_mm * 1e-3)
        assert np.all(np.degrees(np.arccos(np.clip((n * radial).sum(axis=1), -1, 1))) < tol_deg)
    # the plain fit of a line is arbitrary across it: far off the sphere there
    plain = fit_local_surface(path, q, 0.012, outward=measured)
    across = plain.local(np.array([[0.0, 0.004, R], [0.0, -0.004, R]]))[:, :2]
    normals = plain.normal(across)
    assert np.any(normals[:, 2] < np.cos(np.deg2rad(20.0)))
    with pytest.raises(InputError, match="prior_curvature"):
        fit_local_surface(path, q, 0.012, outward=measured, prior_curvature=float("nan"))
