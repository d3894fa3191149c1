"""The one region geometry (falcon_twin.regions) that the safety fixture and guidance's
forbidden regions share: each shape's distance, containment, projection and normals agree."""

import numpy as np
import pytest

from falcon_twin.regions import Box, HalfSpace, Sphere

SHAPES = [
    Sphere([0.0, 0.0, 0.12], 0.01),
    Box([-0.01, -0.02, 0.1], [0.01, 0.0, 0.13]),
]


def _points(n=500, seed=3):
    return np.array([0.0, -0.01, 0.12]) + np.random.default_rng(seed).uniform(-0.03, 0.03, (n, 3))


@pytest.mark.parametrize("shape", SHAPES + [HalfSpace([0.0, 0.0, 0.125], [0.3, 0.0, -1.0])])
def test_contains_is_the_closed_set_of_the_signed_distance(shape):
    pts = _points()
    s = np.array([shape.signed_distance(x) for x in pts])
    inside = shape.contains(pts)  # (N,) at once
    assert inside.shape == (len(pts),)
    assert 0 < inside.sum() < len(pts)
    np.testing.assert_array_equal(inside, s <= 0)
    assert all(bool(shape.contains(x)) == (si <= 0) for x, si in zip(pts, s, strict=True))


@pytest.mark.parametrize("shape", SHAPES)
def test_projection_distance_and_normals_agree(shape):
    pts = _points()
    proj = shape.project(pts)
    assert np.all(shape.distance_outside(proj) <= 1e-15)  # in, or on the surface to rounding
    out = shape.distance_outside(pts)
    for x, p, d in zip(pts, proj, out, strict=True):
        s = shape.signed_distance(x)
        assert d == pytest.approx(max(s, 0.0), abs=1e-15)
        if s <= 0:
            np.testing.assert_array_equal(p, x)  # inside: the point itself
            continue
        assert np.linalg.norm(x - p) == pytest.approx(s, abs=1e-15)  # nearest point
        n = shape.normal(x)
        np.testing.assert_allclose(n, (x - p) / s, atol=1e-12)  # outward, along x - p
        normals = shape.outward_normals(x)
        assert len(normals) >= 1 and np.all(normals @ n > 0)  # the touched faces face out


@pytest.mark.parametrize("shape", SHAPES)
def test_surface_samples_lie_on_the_surface(shape):
    S = shape.surface_samples()
    assert len(S) > 20
    assert max(abs(shape.signed_distance(x)) for x in S) < 1e-15


def test_bad_shapes_name_the_argument():
    with pytest.raises(ValueError, match="sphere radius"):
        Sphere([0, 0, 0], 0.0)
    with pytest.raises(ValueError, match="sphere center"):
        Sphere([0, 0], 0.1)
    with pytest.raises(ValueError, match="low < high"):
        Box([0, 0, 0], [0.1, 0.0, 0.1])
    with pytest.raises(ValueError, match="half-space normal"):
        HalfSpace([0, 0, 0], [0, 0, 0])
