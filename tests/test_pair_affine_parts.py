"""Which parts the whitened pair's detector tests (``carriers/pair_affine.py``) when there is
other geometry beside the marked model: the whole suspect's whitened gap must not hide the
variant the model was marked with (benchmarks/RESULTS-stretch.md, session 13)."""

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.carriers.pair_affine import detect_pair_affine
from meshmark_jax.carriers.pair_affine_embed import choose_pair_affine
from meshmark_jax.carriers.surface_affine import affine_candidates, whitened_gaps
from meshmark_jax.carriers.surface_cells import SurfaceCells
from meshmark_jax.core.errors import MeshGeometryError

KEY = "pair affine parts test key"


def with_a_sheet(mesh: mm.Mesh) -> mm.Mesh:
    """``mesh`` and, beside it, one flat square (two triangles) of 30 times its extent: the
    whole closes to almost no volume for its area, so it cannot be whitened, while its
    largest component is ``mesh`` itself."""
    v = np.asarray(mesh.vertices, np.float64)
    size = 30.0 * float(np.ptp(v, axis=0).max())
    corner = v.max(axis=0) + [size, 0.0, 0.0]
    square = corner + size * np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    n = len(v)
    faces = np.vstack([np.asarray(mesh.faces), [[n, n + 1, n + 2], [n, n + 2, n + 3]]])
    return mm.make_mesh(np.vstack([v, square]), faces)


@pytest.fixture(scope="module")
def pair(spot11k):
    return choose_pair_affine(spot11k, KEY)


def test_added_geometry_does_not_hide_the_whitened_part(pair):
    assert pair.carriers == ("intervals", "surface-affine")
    alone = detect_pair_affine(pair.mesh, KEY)
    suspect = with_a_sheet(pair.mesh)
    with pytest.raises(MeshGeometryError):
        whitened_gaps(suspect)  # the whole suspect has no solid
    found = affine_candidates(suspect, SurfaceCells(), "robust")
    assert len(found.names) > 1  # its largest component among the candidates
    hit = detect_pair_affine(suspect, KEY)
    assert hit.watermarked and hit.carrier == "surface-affine" and hit.carriers_tested == 3
    assert hit.surface_z == pytest.approx(alone.surface_z, abs=0.5)


def test_a_plain_mark_beside_other_geometry_is_read_by_its_own_variant():
    """A bumpy ellipsoid (whitened gap 0.004: it takes the plain surface mark) with a small
    box beside it: the whole suspect's whitened gap is 0.59, which alone would select the
    whitened part only (its z 2.6: the mark lost). Its candidates hold its largest
    component, so both variants are tested and the plain one reads the model's z."""
    sphere = trimesh.creation.icosphere(subdivisions=5)
    v = np.asarray(sphere.vertices)
    theta, phi = np.arccos(v[:, 2]), np.arctan2(v[:, 1], v[:, 0])
    r = 1.0 + 0.08 * np.sin(3 * theta) * np.cos(2 * phi) + 0.05 * np.cos(5 * phi) * np.sin(theta)
    made = choose_pair_affine(mm.make_mesh(v * r[:, None] * [2.0, 1.4, 1.0], sphere.faces), KEY)
    assert made.carriers == ("intervals", "surface")
    box = trimesh.creation.box(extents=(3.2, 0.8, 0.4)).subdivide().subdivide().subdivide()
    n = made.mesh.n_vertices
    suspect = mm.make_mesh(
        np.vstack([made.mesh.vertices, np.asarray(box.vertices) + [6.0, 0.0, 0.0]]),
        np.vstack([made.mesh.faces, np.asarray(box.faces) + n]),
    )
    assert whitened_gaps(suspect)[0] > 0.14  # the whole suspect's gap: whitened only
    hit = detect_pair_affine(suspect, KEY)
    assert hit.watermarked and hit.carrier == "surface" and hit.carriers_tested == 3
    assert hit.surface_z == pytest.approx(detect_pair_affine(made.mesh, KEY).surface_z, abs=0.5)
