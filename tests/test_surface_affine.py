"""The surface mark in the whitened frame (``carriers/surface_affine.py``): a stretch and a
shear keep it, the least move, its null over wrong keys, the many-key path, the gap refusal."""

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.carriers.surface import detect_surface, embed_surface
from meshmark_jax.carriers.surface_affine import (
    MIN_WHITENED_GAP,
    detect_surface_affine,
    detect_surface_affine_many,
    embed_surface_affine,
    surface_affine_displacement,
    whitened_gaps,
)
from meshmark_jax.carriers.surface_cells import SurfaceCells
from meshmark_jax.core.errors import MeshGeometryError, MeshmarkError
from meshmark_jax.core.keys import Key
from meshmark_jax.core.score import z_threshold
from meshmark_jax.detection.affine import whiten

KEY = "surface affine test key"
#: the two-frame test's decision level at alpha 1e-6 (Bonferroni over u2 and -u2)
Z_DECIDE = z_threshold(0.5e-6)


def linear(mesh: mm.Mesh, matrix) -> mm.Mesh:
    c = mesh.vertices.mean(axis=0)
    return mm.make_mesh((mesh.vertices - c) @ np.asarray(matrix).T + c, mesh.faces)


def stretch(s: float, axis) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.eye(3) + (s - 1.0) * np.outer(a, a)


@pytest.fixture(scope="module")
def marked(spot11k) -> mm.Mesh:
    return embed_surface_affine(spot11k, KEY)


@pytest.fixture(scope="module")
def marked_z(marked) -> float:
    return detect_surface_affine(marked, KEY, search="off").z


def test_mark_is_read_unattacked(marked_z):
    assert marked_z > Z_DECIDE + 4.0  # spot11k: about 12


@pytest.mark.parametrize(
    "matrix",
    [stretch(1.10, [1.0, 0.7, -0.4]), np.eye(3) + 0.05 * np.outer([0, 0.6, 0.8], [1, 0, 0])],
    ids=["scale-1.10", "shear-0.05"],
)
def test_stretch_and_shear_keep_the_mark(spot11k, marked, marked_z, matrix):
    """The whitened mark reads the same z after the affine map (to 0.2); the plain frame's
    mark on the same mesh is lost under the same map (why this carrier exists)."""
    attacked = linear(marked, matrix)
    z = detect_surface_affine(attacked, KEY, search="off").z
    assert z == pytest.approx(marked_z, abs=0.2)
    plain = embed_surface(spot11k, KEY)
    plain_z = detect_surface(plain, KEY, search="off").z
    assert detect_surface(linear(plain, matrix), KEY, search="off").z < plain_z - 3.0


def test_least_move(spot11k):
    """The least move's whitened radial part is the whitened displacement's magnitude, and it
    is never longer than the ray move (by 10 % at least on average on this mesh)."""
    _, frame = whiten(spot11k)
    same = dict(scale="whitened", gain="uniform")  # the same whitened displacement
    least = surface_affine_displacement(spot11k, KEY, **same)
    ray = surface_affine_displacement(spot11k, KEY, move="ray", **same)
    d_w = ray @ frame.matrix.T  # the whitened displacement, delta r_hat
    moved = least @ frame.matrix.T
    delta = np.linalg.norm(d_w, axis=1)
    on = delta > 1e-12 * delta.max()
    radial = np.einsum("ij,ij->i", moved[on], d_w[on]) / delta[on]
    np.testing.assert_allclose(radial, delta[on], rtol=1e-9)
    n_least, n_ray = np.linalg.norm(least, axis=1), np.linalg.norm(ray, axis=1)
    assert np.all(n_least <= n_ray * (1 + 1e-12))
    assert np.mean(n_least[on]) < 0.95 * np.mean(n_ray[on])


def test_scale_matches_the_plain_mark(spot11k):
    """``scale="plain"`` (default): the area-weighted normal rms is the plain surface mark's
    (to 1e-9), with or without the gains; ``"vertex"``: the rms over the vertices is; the
    whitened amplitude alone differs from both by over 5 % on spot."""
    from meshmark_jax.carriers.surface import surface_displacement
    from meshmark_jax.carriers.surface_gain import normal_rms, normal_weights

    def rms(d):
        return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))

    weights = normal_weights(spot11k)
    plain = surface_displacement(spot11k, KEY)
    for gain in ("evidence", "uniform"):
        d = surface_affine_displacement(spot11k, KEY, gain=gain)
        assert normal_rms(d, weights) == pytest.approx(normal_rms(plain, weights), rel=1e-9)
    vertex = surface_affine_displacement(spot11k, KEY, scale="vertex", gain="uniform")
    assert rms(vertex) == pytest.approx(rms(plain), rel=1e-9)
    whitened = surface_affine_displacement(spot11k, KEY, scale="whitened", gain="uniform")
    assert abs(rms(whitened) / rms(plain) - 1.0) > 0.05
    assert abs(normal_rms(whitened, weights) / normal_rms(plain, weights) - 1.0) > 0.05


def test_wrong_keys_are_null(marked):
    """200 wrong keys on the marked mesh: each frame's z about N(0, 1), p never under 1e-3."""
    batch = detect_surface_affine_many(marked, [Key.from_secret(70_000 + i) for i in range(200)])
    for frame_z in batch.z_frames.T:  # u2 and -u2
        assert abs(float(np.mean(frame_z))) < 0.3
        assert 0.7 < float(np.std(frame_z)) < 1.3
    assert float(np.min(batch.p_value)) > 1e-3
    assert not batch.watermarked.any()


def test_many_keys_match_one(marked):
    keys = [KEY, "another key", 17]
    batch = detect_surface_affine_many(marked, keys)
    for k, key in enumerate(keys):
        one = detect_surface_affine(marked, key)
        assert batch.z[k] == pytest.approx(one.z, abs=1e-9)
        assert batch.p_value[k] == pytest.approx(one.p_value, rel=1e-9, abs=0)
    assert batch.watermarked[0] and not batch.watermarked[1:].any()


def test_ellipsoid_is_refused():
    """An ellipsoid whitens to a sphere: no gap, the embedding refuses it from the mesh
    alone (``min_gap=None`` lets it through)."""
    ico = trimesh.creation.icosphere(4)
    ellipsoid = mm.make_mesh(np.asarray(ico.vertices) * [2.0, 1.0, 0.5], ico.faces)
    assert whitened_gaps(ellipsoid)[0] < MIN_WHITENED_GAP / 10
    with pytest.raises(MeshGeometryError, match="eigen gap"):
        embed_surface_affine(ellipsoid, KEY)
    assert embed_surface_affine(ellipsoid, KEY, min_gap=None).n_vertices == ellipsoid.n_vertices
    with pytest.raises(MeshmarkError, match="move"):
        embed_surface_affine(ellipsoid, KEY, move="sideways", min_gap=None)
    with pytest.raises(MeshmarkError, match="scale"):
        embed_surface_affine(ellipsoid, KEY, scale="huge", min_gap=None)


def test_settings_travel(spot11k):
    """Larger cells are a different mark: read with the embedding's settings only."""
    wide = SurfaceCells(cell_deg=15.0)
    m = embed_surface_affine(spot11k, KEY, wide)
    assert detect_surface_affine(m, KEY, wide, search="off").z > Z_DECIDE
    assert detect_surface_affine(m, KEY, search="off").z < Z_DECIDE


def test_scene_part_whitened_on_its_own(spot11k, marked, marked_z):
    """The marked model beside a larger unmarked one, the scene stretched: the candidate of
    the marked part, whitened by its own moments, reads it; the whole scene's whitening
    does not (``search="off"``)."""
    ico = trimesh.creation.icosphere(4)
    size = float(np.ptp(spot11k.vertices, axis=0).max())
    blob = np.asarray(ico.vertices) * [1.0, 0.8, 0.6] * size + [3.0 * size, 0.0, 0.0]
    scene = mm.make_mesh(
        np.concatenate([marked.vertices, blob]),
        np.concatenate([marked.faces, np.asarray(ico.faces) + marked.n_vertices]),
    )
    stretched = linear(scene, stretch(1.10, [0.3, 1.0, 0.5]))
    found = detect_surface_affine(stretched, KEY)
    assert found.candidates_tested > 1 and found.candidate != "plain"
    assert found.z == pytest.approx(marked_z, abs=0.5)
    assert found.watermarked
    assert detect_surface_affine(stretched, KEY, search="off").z < Z_DECIDE


def test_hole_filled_by_the_attack(spot11k):
    """An open mesh (a hole cut under spot) marked, then its hole filled by a bulging fan (as
    re-scanning or SDF extraction close holes): read with the holes closed by cone caps
    (default) the mark keeps its z to 1 (the per-cell gains read 14.8 before and 14.2 after,
    the uniform mark 13.1 and 12.9); read on the open surface alone it is lost (1.6)."""
    from meshmark_jax.detection.affine import boundary_caps

    v, f = spot11k.vertices, spot11k.faces
    size = float(np.ptp(v, axis=0).max())
    low = v[np.argmin(v[:, 1])]
    keep = np.linalg.norm(v[f].mean(axis=1) - low, axis=1) > 0.08 * size
    used, inverse = np.unique(f[keep], return_inverse=True)
    holed = mm.make_mesh(v[used], inverse.reshape(-1, 3))

    def filled(m):
        caps, _ = boundary_caps(m.faces, m.n_vertices)
        ring = m.vertices[np.unique(caps[:, :2])]
        apex = ring.mean(axis=0) + [0.0, -0.05 * size, 0.0]
        fan = np.c_[caps[:, :2], np.full(len(caps), m.n_vertices)]
        return mm.make_mesh(np.vstack([m.vertices, apex]), np.vstack([m.faces, fan]))

    for close, lost in ((True, False), (False, True)):
        marked = embed_surface_affine(holed, KEY, close_holes=close)
        z0 = detect_surface_affine(marked, KEY, close_holes=close).z
        z1 = detect_surface_affine(filled(marked), KEY, close_holes=close).z
        assert z0 > Z_DECIDE + 4.0
        assert (z1 < z0 - 5.0) if lost else (z1 == pytest.approx(z0, abs=1.0))


def test_evidence_gains_raise_z_at_the_same_cost(spot11k):
    """``gain="evidence"`` (default): the cells' contributions evened out at the same normal
    rms read a higher z than one amplitude for every cell (spot11k: 14.6 against 12.3 with
    this key), and the weakest cells carry no mark (42 % of the vertices unmoved)."""
    z = {}
    for gain in ("evidence", "uniform"):
        d = surface_affine_displacement(spot11k, KEY, gain=gain)
        z[gain] = detect_surface_affine(mm.make_mesh(spot11k.vertices + d, spot11k.faces), KEY).z
        if gain == "evidence":
            still = np.linalg.norm(d, axis=1) == 0.0
    assert z["evidence"] > z["uniform"] + 0.5
    assert 0.05 < still.mean() < 0.6  # dropped cells (and the polar caps)
    with pytest.raises(MeshmarkError):
        surface_affine_displacement(spot11k, KEY, gain="equal")


def test_choose_gains_by_hand():
    """Step 2 of ``surface_gain`` on a hand-made case: the weakest cells dropped, the strong
    ones turned down to the median kept one, the budget sum g^2 C kept."""
    from meshmark_jax.carriers.surface_gain import choose_gains, refine_gains

    c = np.array([-0.3, 0.5, 0.5, 0.5, 1.0, 2.0, 0.5, 0.5, 0.5, 0.5])
    cost = np.ones_like(c)
    g = choose_gains(c, cost, background=0.1)
    assert g[0] == 0.0  # a cell the mark does not reach: no mark
    kept = g > 0
    assert np.sum(g**2 * cost) == pytest.approx(np.sum(cost), rel=1e-12)
    np.testing.assert_allclose((g * c)[kept], (g * c)[kept].min(), rtol=1e-12)  # equal c
    again = refine_gains(g, np.where(kept, g * c, 0.0))
    np.testing.assert_allclose(again[kept], g[kept], rtol=1e-12)  # nothing left to even out


def _holed_spot(spot11k) -> mm.Mesh:
    """spot11k with a hole cut under it (one boundary loop)."""
    v, f = spot11k.vertices, spot11k.faces
    size = float(np.ptp(v, axis=0).max())
    keep = np.linalg.norm(v[f].mean(axis=1) - v[np.argmin(v[:, 1])], axis=1) > 0.08 * size
    used, inverse = np.unique(f[keep], return_inverse=True)
    return mm.make_mesh(v[used], inverse.reshape(-1, 3))


def test_boundary_and_orientation_from_one_sort(spot11k):
    """Session 13's one-sort edge checks (``affine._EdgeSort``) against the rules written out
    with ``np.unique`` counts: the boundary edges (in face order: the cap triangles), none on
    a closed mesh, and the share of misoriented edges after 40 faces are turned over."""
    from meshmark_jax.detection.affine import _misoriented_share, boundary_caps

    for mesh, n_loops in ((_holed_spot(spot11k), 1), (spot11k, 0)):
        f, n = mesh.faces, mesh.n_vertices
        a, b = f.reshape(-1), f[:, [1, 2, 0]].reshape(-1)
        code = np.minimum(a, b) * n + np.maximum(a, b)
        _, inverse, counts = np.unique(code, return_inverse=True, return_counts=True)
        once = counts[inverse.reshape(-1)] == 1
        caps, loop = boundary_caps(f, n)
        assert np.array_equal(caps[:, :2], np.stack([b[once], a[once]], axis=1))
        assert len(set(loop.tolist())) == n_loops and (len(caps) > 0) == (n_loops > 0)
    flipped = spot11k.faces.copy()
    flipped[:40] = flipped[:40, ::-1]
    directed = flipped.reshape(-1) * spot11k.n_vertices + flipped[:, [1, 2, 0]].reshape(-1)
    _, counts = np.unique(directed, return_counts=True)
    share = np.sum(counts - 1) / directed.size
    assert share > 0 and _misoriented_share(flipped, spot11k.n_vertices) == share


def test_closed_whitening_is_the_whitened_closed_solid_bit_for_bit(spot11k):
    """``affine.closed_whitening`` (the loops found once) gives exactly what sessions 11-12
    built twice, ``closed_solid(whiten(mesh))``, on an open and on a closed mesh."""
    from meshmark_jax.detection.affine import closed_solid, closed_whitening

    for mesh in (_holed_spot(spot11k), spot11k):
        white, frame = closed_whitening(mesh)
        old_white, old_frame = whiten(mesh)
        v, f = closed_solid(old_white)
        assert np.array_equal(white.vertices, v) and np.array_equal(white.faces, f)
        assert np.array_equal(frame.matrix, old_frame.matrix)
    assert len(white.vertices) == spot11k.n_vertices  # closed: no apex added


def test_staged_whitened_evidence_is_surface_evidence_bit_for_bit(spot11k):
    """``affine_evidence.whitened_surface`` then ``.evidence``: the gap ``whitened_gaps``
    reads and the evidence ``surface_evidence`` reads on the closed whitened mesh, exactly
    (the detector's two stages compute the same thing as one call)."""
    from meshmark_jax.carriers.affine_evidence import whitened_surface
    from meshmark_jax.carriers.surface_affine import closed_whitened, whitened_settings
    from meshmark_jax.carriers.surface_stats import surface_evidence

    settings = whitened_settings(SurfaceCells())  # the solid's fourth moments' axes
    for mesh in (_holed_spot(spot11k), spot11k):
        staged = whitened_surface(mesh)
        assert staged.gap == whitened_gaps(mesh)[0]
        got = staged.evidence(settings)
        want = surface_evidence(closed_whitened(mesh)[0], settings)
        assert np.array_equal(got.evidence, want.evidence)
        assert np.array_equal(got.used, want.used)
        assert np.array_equal(got.frame.axes, want.frame.axes)
    flat = mm.make_mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    assert whitened_surface(flat) is None  # a sheet: no solid to whiten


def test_candidate_submesh_renumbers_as_unique(spot11k):
    """``surface_search.candidate_submesh`` without its sort: the vertices and faces of
    ``np.unique``'s renumbering, on a random half of the faces."""
    from meshmark_jax.carriers.surface_search import candidate_submesh

    mask = np.random.default_rng(5).random(spot11k.n_faces) < 0.5
    got = candidate_submesh(spot11k.vertices, spot11k.faces, mask)
    used, inverse = np.unique(spot11k.faces[mask], return_inverse=True)
    assert np.array_equal(got.vertices, spot11k.vertices[used])
    assert np.array_equal(got.faces, inverse.reshape(-1, 3))
