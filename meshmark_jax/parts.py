"""Scenes in files: each object of a multi-object file marked and tested in its own frame.

A GLB/glTF scene (its nodes) or an OBJ file with ``o`` objects (else ``g`` groups) holds
several models. Marked as one mesh, the mark lives in the scene's single canonical frame
(sec. 2), which pulling one object out of the file or moving one node destroys. Here each
object of at least ``MIN_OBJECT_VERTICES`` vertices is marked alone, as the sub-mesh of its
faces in its own frame, and all moved vertices are written back into the one file; so each
object carries the mark by itself, wherever it is put.

Testing a multi-object file tests the whole (``detect``'s frame search) and each object of
at least ``MIN_OBJECT_VERTICES`` vertices in its own frame; the objects are decided by the
file alone (never by a key), so each test's p-value is exact and the Bonferroni bound

.. math::

    p = \\min\\Big(1, (k + 1) \\min(p_\\text{whole}, p_1, \\dots, p_k)\\Big)

over the ``k`` objects tested and the whole is exact for any dependence between them. The
winner names the object that carries the mark.

A file with fewer than two objects (every PLY, OFF and STL file, a one-node scene) has no
parts and is marked and tested exactly as ``embed`` and ``detect`` do.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .core.errors import MarkNotTakenError, MeshGeometryError
from .core.keys import Key
from .core.mesh import Mesh
from .core.params import Params
from .core.score import decide, z_from_p
from .detection.candidates import MIN_PART_VERTICES, combine_p

__all__ = [
    "MIN_OBJECT_VERTICES",
    "ObjectResult",
    "Part",
    "Scene",
    "SceneDetection",
    "SceneEmbedding",
    "check_scene",
    "detect_scene",
    "embed_scene",
    "load_scene",
    "part_mesh",
    "scene_parts",
]

#: Objects with fewer vertices are not marked nor tested on their own: under 1,000 vertices a
#: model marked alone does not reach the 1e-6 level with the default settings (about 1,400
#: are needed; ``candidates.MIN_PART_VERTICES``, ``benchmarks/RESULTS-scenes.md``).
MIN_OBJECT_VERTICES = MIN_PART_VERTICES


class Part(NamedTuple):
    """One object of a file, as a group of the loaded ``Mesh``.

    Attributes:
        name: the file's name for it (glTF node, OBJ ``o`` object or ``g`` group).
        faces: ``(g,) int64`` indices of its faces in ``mesh.faces``.
        vertices: ``(m,) int64`` sorted indices of the vertices those faces use.
    """

    name: str
    faces: np.ndarray
    vertices: np.ndarray


class Scene(NamedTuple):
    """A mesh file read with its objects.

    Attributes:
        mesh: ``load_mesh(path)``'s ``Mesh``, unchanged.
        parts: the objects, the largest first; empty for a file of one object.
    """

    mesh: Mesh
    parts: tuple[Part, ...] = ()


def load_scene(path: str | os.PathLike) -> Scene:
    """``load_mesh(path)`` and the file's objects (``scene_parts``)."""
    from .io import gltf, load_mesh, obj

    path = Path(path)
    mesh = load_mesh(path)
    reader = {".glb": gltf.read_objects, ".gltf": gltf.read_objects, ".obj": obj.read_objects}.get(
        path.suffix.lower()
    )
    if reader is None:
        return Scene(mesh)
    try:
        objects = reader(path, path.read_bytes())
    except (ValueError, IndexError, OSError):  # a file read as one mesh, but not this way
        objects = []
    return Scene(mesh, scene_parts(mesh, objects))


def scene_parts(mesh: Mesh, objects: list[tuple[str, np.ndarray]]) -> tuple[Part, ...]:
    """The objects' ``Part``s of ``mesh``, the largest first; () for fewer than two.

    Args:
        mesh: the file's mesh (unique positions).
        objects: ``[(name, positions (m, 3))]``: each object's vertex positions as the file
            holds them (world coordinates), matched to ``mesh``'s vertices within 1e-6 of
            the largest extent (as the writer matches rows).

    A face belongs to the first object (in file order) holding its three corners; a name
    used twice gets ``#2``, ``#3``.
    """
    if len(objects) < 2:
        return ()
    from scipy.spatial import cKDTree

    v = np.asarray(mesh.vertices, np.float64)
    tree = cKDTree(v)
    tol = 1e-6 * max(float(np.ptp(v, axis=0).max()), 1e-300)
    faces = np.asarray(mesh.faces, np.int64)
    free = np.ones(faces.shape[0], bool)
    parts, seen = [], {}
    for name, points in objects:
        dist, idx = tree.query(np.asarray(points, np.float64).reshape(-1, 3))
        inside = np.zeros(v.shape[0], bool)
        inside[idx[dist <= tol]] = True
        mine = np.flatnonzero(free & inside[faces].all(axis=1))
        if not mine.size:
            continue
        free[mine] = False
        seen[name] = seen.get(name, 0) + 1
        label = name if seen[name] == 1 else f"{name}#{seen[name]}"
        parts.append(Part(label, mine, np.unique(faces[mine])))
    if len(parts) < 2:
        return ()
    return tuple(sorted(parts, key=lambda p: -p.vertices.size))


def part_mesh(mesh: Mesh, part: Part) -> Mesh:
    """The sub-mesh of a part's faces, on its own vertices (``part.vertices``, in order)."""
    faces = np.searchsorted(part.vertices, np.asarray(mesh.faces, np.int64)[part.faces])
    return Mesh(np.asarray(mesh.vertices, np.float64)[part.vertices], faces)


class ObjectResult(NamedTuple):
    """One object of a scene, marked or tested.

    Attributes:
        name: the object's name (``Part.name``).
        vertices: its vertex count.
        tested: whether it was marked (embedding) or tested (detection) on its own; False
            for an object under ``MIN_OBJECT_VERTICES`` (too small to carry a mark).
        z, p_value, n_intervals: its own test, in its own frame (0, 1, 0 when not tested).
        carries_mark: embedding: the mark took on it; detection: its p-value times the
            Bonferroni factor is at most alpha.
        note: why it is not marked or not tested (empty otherwise).
        carriers: embedding: the marks written on it (``embed_report``'s ``carriers``: a crop
            mode's object may fall back to the interval mark, or go without the smooth
            mark); empty where nothing was written, and in a detection.
    """

    name: str
    vertices: int
    tested: bool
    z: float
    p_value: float
    n_intervals: int
    carries_mark: bool
    note: str = ""
    carriers: tuple = ()

    def to_dict(self) -> dict:
        out = self._asdict()
        out["tested"], out["carries_mark"] = bool(self.tested), bool(self.carries_mark)
        out["carriers"] = list(self.carriers)
        return out


def _too_small(part: Part) -> ObjectResult:
    n = int(part.vertices.size)
    return ObjectResult(
        part.name,
        n,
        False,
        0.0,
        1.0,
        0,
        False,
        f"too small to carry a mark ({n:,} vertices < {MIN_OBJECT_VERTICES})",
    )


class SceneEmbedding(NamedTuple):
    """What ``embed_scene`` returns.

    Attributes:
        mesh: the marked mesh (the scene's vertices, each marked object's moved).
        objects: one ``ObjectResult`` per part, the largest first (empty for one object).
        as_one: no object could carry the mark alone, so the scene was marked as one mesh
            (``embed(scene.mesh)``); ``objects`` say why each could not.
        carriers: the marks the file carries (what the mark record names): the scene's own
            (``embed_report``'s) where it was marked as one mesh, else every mark written on
            some object, in sorted order (``records.carriers_of_record`` maps it to the
            detector; empty where no object took the mark).
    """

    mesh: Mesh
    objects: tuple[ObjectResult, ...]
    as_one: bool = False
    carriers: tuple = ()


def _union(results) -> tuple:
    """The marks written on any of ``results``' objects, sorted (``SceneEmbedding.carriers``)."""
    return tuple(sorted({c for r in results for c in r.carriers}))


def embed_scene(
    scene: Scene, key, params: Params | None = None, *, check: bool = True, **options
) -> SceneEmbedding:
    """Mark each object of ``scene`` of ``MIN_OBJECT_VERTICES`` or more in its own frame.

    Each object is the sub-mesh of its faces (``part_mesh``), marked by ``embed`` with its
    own self-check; an object whose mark does not take is left as it was and named, as are
    the objects too small to carry a mark. A vertex shared by two objects is moved by the
    larger one only. A scene without parts is ``embed(scene.mesh, ...)``, and so is one
    where no object can carry the mark alone (``as_one``: small objects that together can).

    Args:
        scene: ``load_scene``'s result.
        key, params: as for ``embed``.
        check: raise ``MarkNotTakenError`` when no object carries the mark.
        options: ``embed``'s keyword options (``method``, ``carriers``, ``config``,
            ``progress``): by default each object gets the whitened pair where its own
            whitened gap allows, else the plain one (``carriers.default.embed``).

    Raises:
        MarkNotTakenError: ``check`` and no object took the mark.
    """
    from .carriers.default import carriers_of_record, embed_report

    params = params or Params()
    key = Key.from_secret(key)
    if not scene.parts:
        whole = embed_report(scene.mesh, key, params, check=check, **options)
        return SceneEmbedding(whole.mesh, (), carriers=tuple(whole.carriers))
    vertices = np.array(scene.mesh.vertices, np.float64, copy=True)
    moved = np.zeros(vertices.shape[0], bool)
    results = []
    for part in scene.parts:
        if part.vertices.size < MIN_OBJECT_VERTICES:
            results.append(_too_small(part))
            continue
        try:
            chosen = embed_report(part_mesh(scene.mesh, part), key, params, check=True, **options)
        except (MarkNotTakenError, MeshGeometryError) as exc:
            results.append(_not_taken(part, exc))
            continue
        free = ~moved[part.vertices]
        vertices[part.vertices[free]] = chosen.mesh.vertices[free]
        moved[part.vertices] = True
        named = tuple(chosen.carriers)
        results.append(
            ObjectResult(part.name, int(part.vertices.size), True, 0.0, 1.0, 0, True, "", named)
        )
    if not moved.any():  # small objects: the scene as one mesh may still carry it
        whole = embed_report(scene.mesh, key, params, check=check, **options)
        return SceneEmbedding(whole.mesh, tuple(results), True, tuple(whole.carriers))
    out = Mesh(vertices, np.array(scene.mesh.faces, copy=True))
    named = _union(results)
    reader = carriers_of_record({"carriers": named})  # the detector the record will select
    checked = check_scene(
        out, scene.parts, results, key, params, raise_if_none=check, carriers=reader
    )
    return SceneEmbedding(out, checked[1], carriers=named)


def _not_taken(part: Part, exc: Exception) -> ObjectResult:
    det = getattr(exc, "detection", None)
    if det is None:  # no usable interval: MeshGeometryError
        return ObjectResult(
            part.name,
            int(part.vertices.size),
            True,
            0.0,
            1.0,
            0,
            False,
            "left unmarked: no usable interval for this key",
        )
    return ObjectResult(
        part.name,
        int(part.vertices.size),
        True,
        det.z,
        det.p_value,
        det.n_intervals,
        False,
        f"left unmarked: the mark did not take (z = {det.z:.2f})",
    )


class SceneDetection(NamedTuple):
    """What ``detect_scene`` returns.

    Attributes:
        detection: the file's ``Detection``: the Bonferroni bound over the whole and the
            objects tested; ``frame`` names the winner (``"object 'spot'"``, or the whole's
            frame), ``frames_tested`` counts every frame behind ``p_value``.
        objects: one ``ObjectResult`` per part, the largest first (empty for one object).
    """

    detection: object
    objects: tuple[ObjectResult, ...]

    def to_dict(self) -> dict:
        out = self.detection.to_dict()
        if self.objects:
            out["objects"] = [o.to_dict() for o in self.objects]
        return out


def detect_scene(
    scene: Scene,
    key,
    params: Params | None = None,
    *,
    search: str | bool = "robust",
    carriers: str = "auto",
) -> SceneDetection:
    """Test a file's whole mesh and each of its objects, combined exactly (module docstring).

    The whole is tested with ``detect(..., search=search)``; each object of
    ``MIN_OBJECT_VERTICES`` or more in its own frame (``search="off"``: an object pulled out,
    or moved with its node, keeps that frame). A scene without parts is ``detect``'s result.
    ``carriers``: ``detect``'s (``carriers.default``: the whitened pair's parts by default,
    ``"all"``, ``"pair-0.4"`` or the intervals alone); each object's parts are chosen by its
    own whitened gap. The winner's ``carrier`` (``"intervals"``, ``"surface-affine"`` or
    ``"surface"``) names the part that carries the mark there.
    """
    from .carriers.default import detect

    params = params or Params()
    key = Key.from_secret(key)
    whole = detect(scene.mesh, key, params, search=search, carriers=carriers)
    if not scene.parts:
        return SceneDetection(whole, ())
    tested = [p for p in scene.parts if p.vertices.size >= MIN_OBJECT_VERTICES]
    alone = {
        p.name: detect(part_mesh(scene.mesh, p), key, params, search="off", carriers=carriers)
        for p in tested
    }
    dets = [whole, *alone.values()]
    k = len(dets)
    p, best = combine_p(np.array([d.p_value for d in dets]), np.full(k, 1.0 / k))
    p, best = float(p), int(best)
    win = dets[best]
    z = float(z_from_p(p)) if p < 1.0 else min(win.z, 0.0)
    combined = win._replace(
        z=z,
        p_value=p,
        watermarked=decide(p, win.n_intervals, params.alpha),
        frame=whole.frame if best == 0 else f"object {tested[best - 1].name!r}",
        frames_tested=whole.frames_tested + k - 1,
        axis_turn_deg=whole.axis_turn_deg if best == 0 else 0.0,
        center_shift=whole.center_shift if best == 0 else 0.0,
    )
    objects = []
    for part in scene.parts:
        d = alone.get(part.name)
        if d is None:
            objects.append(_too_small(part))
            continue
        carries = decide(k * d.p_value, d.n_intervals, params.alpha)
        objects.append(
            ObjectResult(
                part.name,
                int(part.vertices.size),
                True,
                d.z,
                d.p_value,
                d.n_intervals,
                bool(carries),
            )
        )
    return SceneDetection(combined, tuple(objects))


def check_scene(
    marked: Mesh,
    parts: tuple[Part, ...],
    objects,
    key,
    params: Params | None = None,
    *,
    raise_if_none: bool = True,
    carriers: str = "auto",
):
    """The self-check of a marked scene: ``detect_scene`` without the frame search.

    Args:
        marked: the marked mesh (or the file read back).
        parts: the scene's parts (their faces index ``marked.faces`` as the original's).
        objects: ``embed_scene``'s ``ObjectResult``s: the marked ones are re-tested alone, the
            others keep their note.
        key, params: as for ``embed``.
        raise_if_none: raise ``MarkNotTakenError`` when the file is not detected.
        carriers: the carriers to test (``detect_scene``'s).

    Returns:
        ``(Detection of the file, ObjectResult per part)``; a marked object ``carries_mark``
        when detected alone (its own p-value at most alpha).
    """
    params = params or Params()
    found = detect_scene(Scene(marked, parts), key, params, search="off", carriers=carriers)
    tests = {o.name: o for o in found.objects}
    out = []
    for kept in objects:
        if not kept.carries_mark:
            out.append(kept)
            continue
        t = tests[kept.name]
        carries = decide(t.p_value, t.n_intervals, params.alpha)
        note = "" if carries else "the mark did not survive the write"
        out.append(t._replace(carries_mark=bool(carries), note=note, carriers=kept.carriers))
    det = found.detection
    if raise_if_none and not det.watermarked:
        names = ", ".join(f"{o.name} ({o.note or f'z = {o.z:.2f}'})" for o in out) or "none"
        raise MarkNotTakenError(
            f"no object of the scene carries the mark (objects: {names}; file z = {det.z:.2f})", det
        )
    return det, tuple(out)
