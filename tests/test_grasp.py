"""Grasp matrix and quality measures: known answers, invariances, degenerate grasps, validation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handctl.errors import GraspError, InputError
from handctl.model import grasp

RADIUS = 0.025  # [m], the paper's 5 cm sphere


def on_sphere(azimuth_deg, elevation_deg, radius=RADIUS, center=(0.0, 0.0, 0.0)):
    """Contacts (nc, 3) on a sphere and their inward normals (nc, 3)."""
    az = np.radians(np.asarray(azimuth_deg, dtype=float))
    el = np.radians(np.asarray(elevation_deg, dtype=float))
    u = np.stack((np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), axis=-1)
    return np.asarray(center) + radius * u, -u


def equator3():
    return on_sphere([0.0, 120.0, 240.0], [0.0, 0.0, 0.0])


def random_grasp(rng, nc=4):
    az = 360.0 * np.arange(nc) / nc + rng.uniform(-20, 20, nc)
    el = rng.uniform(-35, 35, nc)
    return on_sphere(az, el, center=rng.uniform(-0.1, 0.1, 3))


def skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


# --- grasp matrix ---------------------------------------------------------------------------


def test_grasp_matrix_maps_forces_to_the_object_wrench():
    rng = np.random.default_rng(0)
    p, _ = random_grasp(rng, 4)
    p_ref = rng.normal(size=3) * 0.01
    f = rng.normal(size=(4, 3))
    G = grasp.grasp_matrix(p, p_ref)
    assert G.shape == (6, 12)
    expected = np.concatenate((f.sum(axis=0), np.cross(p - p_ref, f).sum(axis=0)))
    np.testing.assert_allclose(G @ f.ravel(), expected, atol=1e-15)
    for i in range(4):
        np.testing.assert_array_equal(G[:3, 3 * i : 3 * i + 3], np.eye(3))
        np.testing.assert_allclose(G[3:, 3 * i : 3 * i + 3], skew(p[i] - p_ref), atol=0)


def test_frictionless_grasp_matrix_is_the_normal_projection():
    rng = np.random.default_rng(1)
    p, n = random_grasp(rng, 3)
    p_ref = p.mean(axis=0)
    G = grasp.grasp_matrix(p, p_ref)
    Gn = grasp.grasp_matrix(p, p_ref, "frictionless", n)
    assert Gn.shape == (6, 3)
    for i in range(3):
        np.testing.assert_allclose(Gn[:, i], G[:, 3 * i : 3 * i + 3] @ n[i], atol=1e-15)


def test_unchecked_fast_path_equals_the_checked_one():
    rng = np.random.default_rng(2)
    p, _ = random_grasp(rng, 5)
    ref = p.mean(axis=0)
    np.testing.assert_array_equal(grasp.grasp_matrix(p, ref), grasp._grasp_matrix_unchecked(p, ref))
    G = grasp.grasp_matrix(p, ref)
    np.testing.assert_array_equal(grasp.grasp_matrix(p, ref, check=False), G)


# --- measures -------------------------------------------------------------------------------


def test_known_answers_three_contacts_at_120_degrees():
    # G G^T = diag(3 I, 1.5 R^2, 1.5 R^2, 3 R^2) about the centre
    p, _ = equator3()
    G = grasp.grasp_matrix(p, p.mean(axis=0))
    R = RADIUS
    assert grasp.stability(G) == pytest.approx(np.sqrt(27 * 1.5 * 1.5 * 3) * R**3, rel=1e-12)
    assert grasp.sigma_min(G) == pytest.approx(np.sqrt(1.5) * R, rel=1e-12)
    assert grasp.isotropy(G) == pytest.approx(R / np.sqrt(2.0), rel=1e-12)
    # unit-consistent with the characteristic length R: the torque rows become O(1)
    assert grasp.stability(G, torque_scale=R) == pytest.approx(13.5, rel=1e-12)
    assert grasp.sigma_min(G, torque_scale=R) == pytest.approx(np.sqrt(1.5), rel=1e-12)
    np.testing.assert_allclose(
        grasp.singular_values(G), [np.sqrt(3)] * 3 + [np.sqrt(3) * R] + [np.sqrt(1.5) * R] * 2
    )


@pytest.mark.parametrize("seed", range(5))
def test_measures_invariant_under_rigid_motion_with_centroid_reference(seed):
    rng = np.random.default_rng(seed)
    p, _ = random_grasp(rng, 4)
    R = Rotation.random(random_state=seed).as_matrix()
    q = p @ R.T + rng.normal(size=3)
    G = grasp.grasp_matrix(p, p.mean(axis=0))
    H = grasp.grasp_matrix(q, q.mean(axis=0))
    for measure in (grasp.stability, grasp.sigma_min, grasp.isotropy):
        assert measure(H) == pytest.approx(measure(G), rel=1e-9)
        assert measure(H, torque_scale=RADIUS) == pytest.approx(
            measure(G, torque_scale=RADIUS), rel=1e-9
        )


def test_measures_depend_on_the_reference_point():
    rng = np.random.default_rng(7)
    p, _ = random_grasp(rng, 4)
    G = grasp.grasp_matrix(p, p.mean(axis=0))
    G_off = grasp.grasp_matrix(p, p.mean(axis=0) + np.array([0.05, 0.0, 0.0]))
    assert grasp.stability(G_off) == pytest.approx(grasp.stability(G), rel=1e-9)  # det(T) = 1
    L = RADIUS
    assert grasp.sigma_min(G_off, L) != pytest.approx(grasp.sigma_min(G, L), rel=1e-2)
    assert grasp.isotropy(G_off, L) != pytest.approx(grasp.isotropy(G, L), rel=1e-2)


def test_collinear_contacts_lose_rank():
    rng = np.random.default_rng(3)
    axis = rng.normal(size=3)
    p = np.outer(np.linspace(-0.02, 0.02, 4), axis / np.linalg.norm(axis)) + rng.normal(size=3)
    G = grasp.grasp_matrix(p, p.mean(axis=0))
    p3 = equator3()[0]
    good = grasp.stability(grasp.grasp_matrix(p3, p3.mean(axis=0)))
    assert grasp.stability(G) <= 1e-12 * good
    assert grasp.sigma_min(G) <= 1e-12
    assert grasp.isotropy(G) <= 1e-10


def test_two_contacts_have_rank_five_and_frictionless_few_columns_zero():
    p, n = on_sphere([0.0, 180.0], [0.0, 0.0])
    G = grasp.grasp_matrix(p, p.mean(axis=0))
    assert grasp.stability(G) <= 1e-20
    assert grasp.sigma_min(G) <= 1e-15
    Gn = grasp.grasp_matrix(p, p.mean(axis=0), "frictionless", n)
    assert grasp.stability(Gn) == 0.0 and grasp.sigma_min(Gn) == 0.0


# --- friction cones, closure, Ferrari-Canny -------------------------------------------------


def test_friction_pyramid_edges_lie_on_the_cone():
    rng = np.random.default_rng(4)
    _, n = random_grasp(rng, 3)
    mu, k = 0.4, 6
    edges = grasp.friction_pyramid(n, mu, k)
    assert edges.shape == (3, k, 3)
    fn = np.einsum("ikj,ij->ik", edges, n)
    np.testing.assert_allclose(fn, 1.0, atol=1e-14)
    ft = edges - fn[..., None] * n[:, None, :]
    np.testing.assert_allclose(np.linalg.norm(ft, axis=2), mu, atol=1e-14)
    frames = grasp.contact_frames(n)
    np.testing.assert_allclose(frames @ frames.transpose(0, 2, 1), [np.eye(3)] * 3, atol=1e-14)
    np.testing.assert_allclose(np.cross(frames[:, 0], frames[:, 1]), n, atol=1e-14)


def test_force_closure_good_three_finger_grasp():
    p, n = equator3()
    assert grasp.is_force_closure(p, n, mu=0.5)
    eps = grasp.ferrari_canny_l1(p, n, mu=0.5)
    assert eps > 1e-3
    assert grasp.ferrari_canny_l1(p, n, mu=1.0) > eps  # more friction, larger ball


def test_contacts_above_the_equator_need_friction_to_hold():
    # all normals tilt 30 deg downward: an upward force needs atan(mu) > 30 deg
    p, n = on_sphere([0.0, 120.0, 240.0], [30.0, 30.0, 30.0])
    assert not grasp.is_force_closure(p, n, mu=0.3)
    assert grasp.ferrari_canny_l1(p, n, mu=0.3) == 0.0
    assert grasp.is_force_closure(p, n, mu=1.0)
    assert grasp.ferrari_canny_l1(p, n, mu=1.0) > 0.0


def test_two_antipodal_contacts_are_never_force_closure():
    # the torque about their axis cannot be resisted: a degenerate (5D) wrench hull
    p, n = on_sphere([0.0, 180.0], [0.0, 0.0])
    for mu in (0.1, 1.0, 3.0):
        assert grasp.ferrari_canny_l1(p, n, mu) == 0.0
        assert not grasp.is_force_closure(p, n, mu)


def test_ferrari_canny_invariant_under_rigid_motion_up_to_the_pyramid_orientation():
    # the pyramid's orientation about each normal comes from the contact frame, which does not
    # rotate with the grasp: only the circular-cone limit is exactly invariant
    rng = np.random.default_rng(5)
    p, n = random_grasp(rng, 4)
    R = Rotation.random(random_state=5).as_matrix()
    q, m = p @ R.T + rng.normal(size=3), n @ R.T
    k = 32
    a = grasp.ferrari_canny_l1(p, n, 0.5, k, torque_scale=RADIUS)
    b = grasp.ferrari_canny_l1(q, m, 0.5, k, torque_scale=RADIUS)
    assert a > 0.0
    assert b == pytest.approx(a, rel=1.0 - np.cos(np.pi / k))


# --- validation -----------------------------------------------------------------------------


Z2, Z3, O2, O3 = np.zeros((2, 3)), np.zeros(3), np.ones((2, 3)), np.ones((3, 3))


@pytest.mark.parametrize(
    ("call", "names"),
    [
        (lambda: grasp.grasp_matrix(np.zeros((3, 2)), np.zeros(3)), ["p_world_contact", "(nc, 3)"]),
        (lambda: grasp.grasp_matrix(np.zeros((3, 3)), np.zeros(2)), ["p_world_ref", "(3,)"]),
        (lambda: grasp.grasp_matrix([[np.nan, 0, 0]], np.zeros(3)), ["p_world_contact", "NaN"]),
        (lambda: grasp.grasp_matrix([[np.inf, 0, 0]], np.zeros(3)), ["p_world_contact"]),
        (lambda: grasp.grasp_matrix(np.zeros((2, 3)), np.zeros(3), "soft"), ["contact_model"]),
        (
            lambda: grasp.grasp_matrix(Z2, Z3, "frictionless"),
            ["n_world_contact"],
        ),
        (
            lambda: grasp.grasp_matrix(
                np.zeros((2, 3)), np.zeros(3), "frictionless", np.ones((2, 3))
            ),
            ["n_world_contact", "unit"],
        ),
        (
            lambda: grasp.grasp_matrix(
                np.zeros((2, 3)), np.zeros(3), "frictionless", np.ones((3, 3))
            ),
            ["n_world_contact", "(2, 3)"],
        ),
        (lambda: grasp.stability(np.zeros((5, 6))), ["G", "(6, m)"]),
        (lambda: grasp.stability(np.full((6, 6), np.nan)), ["G", "NaN"]),
        (lambda: grasp.stability(np.eye(6), torque_scale=-1.0), ["torque_scale"]),
        (lambda: grasp.friction_pyramid(equator3()[1], 0.0, 8), ["mu", "> 0"]),
        (lambda: grasp.friction_pyramid(equator3()[1], 0.5, 2), ["n_faces", ">= 3"]),
        (lambda: grasp.ferrari_canny_l1(*equator3(), mu=-0.5), ["mu"]),
    ],
)
def test_bad_input_raises_grasp_error_naming_the_argument(call, names):
    with pytest.raises(GraspError) as info:
        call()
    assert isinstance(info.value, InputError)
    for name in names:
        assert name in str(info.value)
