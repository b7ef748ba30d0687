"""Property-based tests (hypothesis) over random meshes, keys and similarity transforms.

Meshes are bumpy ellipsoids on one icosphere connectivity (so one compilation serves every
example) with a clear principal axis. Properties: the detection statistics are invariant to
rotations (including reflections and axis flips), scaling, translation and vertex/face
reordering; ``embed`` never modifies its input; ``detect_many`` equals a loop of ``detect``
on both of its paths (sorted and vmap).
Runs are derandomised so that the suite is reproducible; budgets are small (< 60 s).
"""

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import meshmark_jax as mm

SPHERE = trimesh.creation.icosphere(4)  # 2562 vertices, 5120 faces
SETTINGS = dict(deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))


@st.composite
def ellipsoids(draw) -> mm.Mesh:
    axes = [draw(st.floats(1.0, 1.4)), draw(st.floats(0.5, 0.7)), draw(st.floats(0.25, 0.4))]
    noise = draw(st.floats(0.005, 0.03))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    radial = 1.0 + noise * rng.standard_normal((SPHERE.vertices.shape[0], 1))
    return mm.make_mesh(SPHERE.vertices * radial * axes, SPHERE.faces)


@st.composite
def similarities(draw):
    """(orthogonal 3x3 matrix, possibly a reflection; scale; translation; permutation seed)."""
    q = np.array([draw(st.floats(-1, 1)) for _ in range(4)])
    q = q / np.linalg.norm(q) if np.linalg.norm(q) > 1e-3 else np.array([1.0, 0, 0, 0])
    rot = trimesh.transformations.quaternion_matrix(q)[:3, :3]
    if draw(st.booleans()):
        rot = rot @ np.diag([1.0, 1.0, -1.0])
    scale = 10.0 ** draw(st.floats(-3, 3))
    shift = np.array([draw(st.floats(-100, 100)) for _ in range(3)])
    return rot, scale, shift, draw(st.integers(0, 2**32 - 1))


def apply(mesh: mm.Mesh, rot, scale, shift, seed) -> mm.Mesh:
    rng = np.random.default_rng(seed)
    perm = rng.permutation(mesh.n_vertices)
    inv = np.empty_like(perm)
    inv[perm] = np.arange(perm.size)
    v = scale * mesh.vertices[perm] @ rot.T + shift
    f = inv[mesh.faces][rng.permutation(mesh.n_faces)]
    return mm.make_mesh(v, f)


@settings(max_examples=25, **SETTINGS)
@given(mesh=ellipsoids(), sim=similarities(), key=st.integers(0, 2**64))
def test_detection_statistics_are_similarity_and_order_invariant(mesh, sim, key):
    a = mm.detect(mesh, key, carriers="intervals")  # the interval statistic (sim may reflect)
    b = mm.detect(apply(mesh, *sim), key, carriers="intervals")
    assert a.eigen_gap > 0.1  # the strategy's promise: a well-defined principal axis
    # float32 kernels: a vertex on an interval boundary or a tail threshold may flip.
    assert abs(a.n_intervals - b.n_intervals) <= 1
    assert abs(a.ratio - b.ratio) < 5e-3
    assert abs(a.z - b.z) < 0.15
    assert abs(a.eigen_gap - b.eigen_gap) < 1e-3
    assert not a.watermarked and not b.watermarked  # no mark was embedded


@settings(max_examples=8, **SETTINGS)
@given(mesh=ellipsoids(), key=st.integers(0, 2**64))
def test_embed_never_modifies_its_input(mesh, key):
    v_before, f_before = mesh.vertices.copy(), mesh.faces.copy()
    marked = mm.embed(mesh, key, mm.Params(passes=1), check=False)
    np.testing.assert_array_equal(mesh.vertices, v_before)
    np.testing.assert_array_equal(mesh.faces, f_before)
    assert marked.vertices is not mesh.vertices and marked.faces is not mesh.faces
    assert np.any(marked.vertices != v_before)
    np.testing.assert_array_equal(marked.faces, f_before)


@pytest.mark.parametrize("method", ["sorted", "vmap"])
@settings(max_examples=12, **SETTINGS)
@given(mesh=ellipsoids(), keys=st.lists(st.integers(0, 2**64), min_size=1, max_size=6))
def test_detect_many_equals_the_loop(method, mesh, keys):
    batch = mm.detect_many(mesh, keys, chunk=4, method=method)
    # the sorted path sums squares in float64 (batched.py), the loop in float32
    rtol, atol = (1e-5, 1e-6) if method == "vmap" else (1e-4, 1e-5)
    for i, key in enumerate(keys):
        one = mm.detect(mesh, key)
        assert batch.n_intervals[i] == one.n_intervals
        np.testing.assert_allclose(
            [batch.ratio[i], batch.z[i], batch.null_mean[i], batch.null_sd[i]],
            [one.ratio, one.z, one.null_mean, one.null_sd],
            rtol=rtol,
            atol=atol,
        )
        assert bool(batch.watermarked[i]) == one.watermarked


def test_false_alarms_of_300_random_keys_on_spot(spot, spot_marked):
    """Fast version of benchmarks/false_alarm_study.py: z is exactly standardised under the
    null (mean 0, variance 1 given the mesh), and p_value <= alpha no more often than alpha."""
    keys = [10**12 + i for i in range(300)]  # the study's trial keys; 1234 is not among them
    zs, alarms = [], {1e-2: 0, 1e-3: 0}
    for mesh in (spot, spot_marked):
        batch = mm.detect_many(mesh, keys, carriers="intervals")
        zs.append(batch.z)
        for a in alarms:
            alarms[a] += int(np.sum(batch.p_value <= a))
        assert not batch.watermarked.any()
    z = np.concatenate(zs)
    assert abs(z.mean()) < 0.25 and 0.8 < z.std() < 1.2  # 4 standard errors for 600 draws
    # Nominal counts are 6 and 0.6 of 600; allow the binomial 99.9 % upper bound.
    assert alarms[1e-2] <= 15 and alarms[1e-3] <= 4
