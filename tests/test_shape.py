"""Shape fits of the contact cloud: known answers on synthetic noisy points."""

import numpy as np
import pytest

from handctl.errors import InputError
from handctl.model.shape import fit_quadric, fit_sphere


def patch(rng, n, centre, radii, noise, spread=1.2):
    """Noisy points on a cap of an ellipsoid (contacts cover only part of an object)."""
    u = rng.normal(size=(n, 3))
    u[:, 2] = np.abs(u[:, 2]) + spread  # one hemisphere-ish cap, as fingertips sample it
    u /= np.linalg.norm(u, axis=1)[:, None]
    return centre + u * radii + rng.normal(scale=noise, size=(n, 3))


def test_sphere_fit_recovers_radius_under_tactile_noise():
    rng = np.random.default_rng(1)
    c = np.array([0.01, -0.02, 0.005])
    p = patch(rng, 2000, c, 0.025, 0.003, spread=0.0)  # the paper's 3 mm noise
    fit = fit_sphere(p)
    assert fit.radius == pytest.approx(0.025, abs=0.0005)
    np.testing.assert_allclose(fit.centre, c, atol=0.001)


def test_quadric_fit_recovers_ellipsoid_axes():
    rng = np.random.default_rng(2)
    radii = np.array([0.025, 0.025, 0.03])
    p = patch(rng, 3000, np.zeros(3), radii, 0.0003, spread=-0.5)
    fit = fit_quadric(p)
    assert fit.is_ellipsoid
    np.testing.assert_allclose(fit.semi_axes, np.sort(radii), rtol=0.05)


def test_fits_reject_too_few_or_bad_points():
    with pytest.raises(InputError, match="at least 4"):
        fit_sphere(np.zeros((3, 3)))
    with pytest.raises(InputError, match="shape"):
        fit_sphere(np.zeros((5, 2)))
