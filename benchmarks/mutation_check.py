"""Mutation check: every fixed test must fail on a deliberately broken implementation.

    python benchmarks/mutation_check.py                 # every mutation (about 10-20 min)
    python benchmarks/mutation_check.py --only rule     # the mutations whose name has "rule"
    python benchmarks/mutation_check.py --list

Each mutation is a text substitution in one package file. The package and the tests are
copied into a temporary folder (the working tree is never edited); for each mutation the
file is broken there, the named tests run (``pytest -x -q``), and the file is restored. A
mutation is *caught* when pytest reports failing tests (exit status 1); one that survives
(status 0) points at a weak test. Any other status (collection error, no test selected) is
reported as an error, not as a catch. Before the mutations, each distinct test selection runs
once on the unbroken copy and must pass, so a catch is the mutation's doing.

Results: benchmarks/results/mutation.json (one row per mutation) and a Markdown table on
stdout (benchmarks/RESULTS-mutation.md holds the committed run).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]


class Mutation(NamedTuple):
    name: str
    file: str  # package file, relative to meshmark_jax/
    edits: tuple[tuple[str, str], ...]  # (old, new): each old must occur exactly once
    tests: tuple[str, ...]  # pytest arguments (files, -k expressions)
    what: str


def _m(name, file, edits, tests, what) -> Mutation:
    return Mutation(name, file, tuple(edits), tuple(tests), what)


STATS = ("tests/test_statistics.py",)
SORTED = ("tests/test_detect.py", "tests/test_properties.py", "-k", "sorted")
VMAP = ("tests/test_detect.py", "tests/test_properties.py", "-k", "vmap")
LAYOUT = ("tests/test_layout.py",)
AFFINE = ("tests/test_affine_frame.py",)
EITHER = ("tests/test_affine_either.py",)
AREA_LAYOUT = ("tests/test_affine_layout.py",)

MUTATIONS = [
    # statistics.py: the usable rule and eqs 6-7, 9-10
    _m(
        "usable: one value a side",
        "core/statistics.py",
        [("(n_neg >= 2) & (n_pos >= 2)", "(n_neg >= 1) & (n_pos >= 1)")],
        STATS,
        "usable_rule asks one value on each side instead of two",
    ),
    _m(
        "usable: count > min_vertices",
        "core/statistics.py",
        [("(count >= min_vertices)", "(count > min_vertices)")],
        STATS,
        "an interval of exactly min_vertices vertices is dropped",
    ),
    _m(
        "usable: labels ignored",
        "core/statistics.py",
        [("(labels != 0) & (count", "(labels == labels) & (count")],
        STATS,
        "padding intervals (label 0) take part",
    ),
    _m(
        "sigma: n instead of n - 1 (eqs 6-7)",
        "core/statistics.py",
        [("jnp.maximum(n - 1.0, 1.0)", "jnp.maximum(n, 1.0)")],
        STATS,
        "biased variance in sigma_l and sigma_r",
    ),
    _m(
        "sigma: same shared formula, soft detector",
        "core/statistics.py",
        [("jnp.maximum(n - 1.0, 1.0)", "jnp.maximum(n, 1.0)")],
        ("tests/test_soft.py", "-k", "reference"),
        "the one sigma formula, seen from the soft detector's reference test",
    ),
    _m(
        "sigma_l from the positive side",
        "core/statistics.py",
        [
            (
                "sigma_estimate(seg(jnp.where(neg, d * d, 0.0)), n_neg)",
                "sigma_estimate(seg(jnp.where(pos, d * d, 0.0)), n_pos)",
            )
        ],
        STATS,
        "eq 6 computed on the positive residuals",
    ),
    _m(
        "tails: sigmas crossed (eqs 9-10)",
        "core/statistics.py",
        [
            (
                "return d > b * sigma_l, d < -(b * sigma_r)",
                "return d > b * sigma_r, d < -(b * sigma_l)",
            )
        ],
        STATS,
        "I_r measured against sigma_r and I_l against sigma_l",
    ),
    _m(
        "n_neg and n_pos swapped in the result",
        "core/statistics.py",
        [
            (
                "return IntervalStats(count, n_neg, n_pos,",
                "return IntervalStats(count, n_pos, n_neg,",
            )
        ],
        STATS,
        "the count fields the old test never compared",
    ),
    # score.py: D_w, its null, z (eqs 14-15)
    _m(
        "D_w: labels read the other tail (eq 14)",
        "core/score.py",
        [("jnp.where(labels == 1, p_r, p_l)", "jnp.where(labels == 1, p_l, p_r)")],
        STATS,
        "a +1 interval scores its left tail",
    ),
    _m(
        "null mean: right tail twice",
        "core/score.py",
        [("0.5 * (p_r + p_l)) / mm", "0.5 * (p_r + p_r)) / mm")],
        STATS,
        "the conditional null mean ignores the left tail",
    ),
    _m(
        "null sd: sum for difference",
        "core/score.py",
        [("half = 0.5 * (p_r - p_l)", "half = 0.5 * (p_r + p_l)")],
        STATS,
        "the null variance from (p_r + p_l) / 2",
    ),
    _m(
        "z: sign flipped",
        "core/score.py",
        [
            (
                "(null_mean - ratio) / jnp.where(ok, null_sd, 1.0)",
                "(ratio - null_mean) / jnp.where(ok, null_sd, 1.0)",
            )
        ],
        STATS,
        "z measured the wrong way round (hard path)",
    ),
    # rule.py: eq 5
    _m(
        "rule: offsets all zero",
        "embedding/rule.py",
        [("return jnp.where(g2, -target * thr_l - d, delta)", "return jnp.zeros_like(d)")],
        ("tests/test_embed.py", "-k", "eq5"),
        "rule_offsets moves nothing",
    ),
    _m(
        "rule: wrong side moved",
        "embedding/rule.py",
        [
            ("g1 = usable & (labels > 0)", "g1 = usable & (labels < 0)"),
            ("g2 = usable & (labels < 0)", "g2 = usable & (labels > 0)"),
        ],
        ("tests/test_embed.py", "-k", "eq5"),
        "G1 acts on -1 intervals and G2 on +1",
    ),
    _m(
        "rule: lands with the other sigma",
        "embedding/rule.py",
        [("jnp.where(g1, target * thr_r - d, 0.0)", "jnp.where(g1, target * thr_l - d, 0.0)")],
        ("tests/test_embed.py", "-k", "eq5"),
        "G1's target is target * b * sigma_r",
    ),
    # the two many-key detector paths
    _m(
        "sorted path: n_neg and n_pos swapped",
        "detection/batched.py",
        [
            (
                "n_neg, n_pos = rows[..., 0], rows[..., 1]",
                "n_neg, n_pos = rows[..., 1], rows[..., 0]",
            )
        ],
        SORTED,
        "the sorted statistics mix up the sides",
    ),
    _m(
        "sorted path: last chunk misaligned",
        "detection/batched.py",
        [("[np.asarray(a)[:keep] for a in out]", "[np.asarray(a)[-keep:] for a in out]")],
        SORTED,
        "a padded last chunk returns the padding keys' rows",
    ),
    _m(
        "vmap path: keys reversed",
        "detection/detect.py",
        [
            (
                "jax.lax.map(one, intervals, batch_size=chunk)",
                "jax.lax.map(one, jax.tree_util.tree_map(lambda a: a[::-1], intervals), "
                "batch_size=chunk)",
            )
        ],
        VMAP,
        "the vmap path answers keys in the wrong order",
    ),
    _m(
        "vmap path: padded keys kept",
        "detection/detect.py",
        [("lambda a: np.asarray(a)[:k], out", "lambda a: np.asarray(a)[-k:], out")],
        VMAP,
        "the vmap path drops real keys for padding copies",
    ),
    # optimiser
    _m(
        "optimizer= ignored",
        "embedding/optimize.py",
        [
            (
                "optimizer = config.optimizer or _default_optimizer()",
                "optimizer = _default_optimizer()",
            )
        ],
        ("tests/test_optimize.py", "-k", "user_optimizer"),
        "the user's optax optimiser unused",
    ),
    # padding rule
    _m(
        "padding: two buckets per octave",
        "core/padding.py",
        [("k = n.bit_length() - 3", "k = n.bit_length() - 2")],
        ("tests/test_batched.py", "-k", "padding_rule"),
        "coarser buckets (up to 50 % padding)",
    ),
    _m(
        "padding: rounds down",
        "core/padding.py",
        [("return -(-n // quantum) * quantum", "return (n // quantum) * quantum")],
        ("tests/test_batched.py", "-k", "padding_rule"),
        "a bucket smaller than the length",
    ),
    # OBJ relative indices
    _m(
        "OBJ: relative index from the v count for every kind",
        "io/obj.py",
        [("index = seen[slot] + int(part) + 1", "index = seen[0] + int(part) + 1")],
        ("tests/test_io_obj.py",),
        "vt/vn relative indices counted against v rows",
    ),
    _m(
        "OBJ: relative index off by one",
        "io/obj.py",
        [("index = seen[slot] + int(part) + 1", "index = seen[slot] + int(part)")],
        ("tests/test_io_obj.py",),
        "-1 points at the row before the last",
    ),
    _m(
        "OBJ: relative indices left to trimesh",
        "io/obj.py",
        [("if _RELATIVE.search(raw):", "if False:")],
        ("tests/test_io_obj.py",),
        "the fix switched off",
    ),
    # write read-back verification
    _m(
        "write: coordinates not compared",
        "io/write.py",
        [("if not err <= tol:", "if False:")],
        ("tests/test_io_formats.py", "-k", "read_back"),
        "a file that reads back elsewhere is kept",
    ),
    _m(
        "write: face count not compared",
        "io/write.py",
        [("if got.shape != want.shape:", "if False:")],
        ("tests/test_io_formats.py", "-k", "read_back"),
        "a file that lost faces is kept (the corner comparison then fails on shapes)",
    ),
    # layout
    _m(
        "layout: an import circle (lazy)",
        "core/score.py",
        [
            (
                "    return float(z_from_p(alpha))\n",
                "    from ..detection.detect import detect  # noqa: F401\n\n"
                "    return float(z_from_p(alpha))\n",
            )
        ],
        LAYOUT,
        "score imports detect inside a function: score -> detect -> score",
    ),
    _m(
        "layout: detection path imports the metrics",
        "core/analysis.py",
        [
            (
                "from __future__ import annotations\n",
                "from __future__ import annotations\n\nfrom .. import metrics  # noqa: F401\n",
            )
        ],
        LAYOUT,
        "analysis (detection path) reaches the distortion metrics",
    ),
    _m(
        "layout: a file over the line limit",
        "core/padding.py",
        [("STEPS = (4, 5, 6, 7)\n", "STEPS = (4, 5, 6, 7)\n" + "\n" * 450)],
        LAYOUT,
        "padding.py grows past the limit",
    ),
    _m(
        "layout: a function over the line limit",
        "core/padding.py",
        [("    quantum = 1 << k\n", "    quantum = 1 << k\n" + "    quantum = quantum\n" * 80)],
        LAYOUT,
        "padded_size grows past the limit",
    ),
    # metrics
    _m(
        "MRMS: min of the two sides",
        "metrics/distortion.py",
        [("max(_rms(sd.a_to_b), _rms(sd.b_to_a))", "min(_rms(sd.a_to_b), _rms(sd.b_to_a))")],
        ("tests/test_metrics.py", "-k", "mrms"),
        "MRMS takes the smaller one-sided RMS",
    ),
    _m(
        "distortion_report: sampled vertices unweighted",
        "metrics/report.py",
        [("weight = n_used / keep", "weight = 1.0")],
        ("tests/test_metrics.py", "-k", "max_vertices"),
        "beyond max_vertices the MRMS estimate is biased to the area samples",
    ),
    # the affine frame (issue 21) and the parts' sub-meshes
    _m(
        "affine: second volume moment / 10",
        "detection/affine.py",
        [("/ (20.0 * total)", "/ (10.0 * total)")],
        AFFINE + ("-k", "cube"),
        "the tetrahedra's second moment off by a factor 2",
    ),
    _m(
        "affine: no cone caps",
        "detection/affine.py",
        [("    if caps.size:", "    if False:")],
        AFFINE + ("-k", "cone_caps"),
        "open meshes' holes left open (apex-dependent moments)",
    ),
    _m(
        "affine: C^1/2 for C^-1/2",
        "detection/affine.py",
        [("np.diag(ev**-0.5)", "np.diag(ev**0.5)")],
        AFFINE + ("-k", "undoes"),
        "the whitening squares the anisotropy instead of removing it",
    ),
    _m(
        "affine: the frame setting ignored",
        "detection/affine.py",
        [('    if params.frame != "affine":', "    if True:")],
        AFFINE + ("-k", "stretch"),
        "detect never whitens",
    ),
    _m(
        "affine: least move along W",
        "embedding/affine_embed.py",
        [("w2 = w @ w", "w2 = w")],
        AFFINE + ("-k", "least_move"),
        "the rule's move changes the whitened radius wrongly",
    ),
    _m(
        "affine: budget without the stretch",
        "embedding/affine_embed.py",
        [("/ (stretch * _diagonal(white.vertices))", "/ _diagonal(white.vertices)")],
        AFFINE + ("-k", "budget"),
        "the optimiser's converted budget can exceed the original's",
    ),
    _m(
        "area layout: no spread (each face's area at its smallest theta)",
        "core/layout.py",
        [("hi = jnp.maximum(hi, lo + MIN_SPREAD)", "hi = lo + MIN_SPREAD")],
        AREA_LAYOUT + ("-k", "sampling or sphere"),
        "the area quantile follows the sampling",
    ),
    _m(
        "area layout: the analysis ignores the layout",
        "core/analysis.py",
        [("params.moments, params.layout)", 'params.moments, "angle")')],
        AREA_LAYOUT + ("-k", "padded or found"),
        "layout='area' analyses on the polar angle",
    ),
    _m(
        "area layout: the record writes the default layout",
        "io/record.py",
        [('("layout", "angle")', '("layout", "")')],
        AREA_LAYOUT + ("-k", "recorded"),
        "default records gain a field older releases refuse",
    ),
    _m(
        "either frame: no Bonferroni weight",
        "detection/either_frame.py",
        [("for d in dets]), w)", "for d in dets]), np.ones(2))")],
        EITHER + ("-k", "bonferroni"),
        "testing two frames at the one-frame price",
    ),
    _m(
        "either frame: the many-key choice inverted",
        "detection/either_frame.py",
        [("for b in batches]), w)", "for b in batches]), w)\n    best = 1 - best")],
        EITHER + ("-k", "many"),
        "detect_many_either_frame reports the other frame's figures",
    ),
    _m(
        "either frame: the gap before the whitening",
        "detection/either_frame.py",
        [("canonical_frame(whiten(mesh)[0])", "canonical_frame(mesh)")],
        EITHER + ("-k", "fit"),
        "affine_fit misses ill-conditioned whitened axes",
    ),
    _m(
        "parts: sub-mesh of every face",
        "detection/part_analysis.py",
        [
            (
                "kept = np.asarray(faces)[np.asarray(candidate.face_weights) > 0]",
                "kept = np.asarray(faces)",
            )
        ],
        ("tests/test_part_analysis.py", "-k", "match"),
        "a part's sub-mesh is the whole scene",
    ),
    _m(
        "parts: centre left in the sub-mesh's coordinates",
        "detection/part_analysis.py",
        [
            (
                "center = ((center - scene_norm.offset) / scene_norm.scale).astype(np.float32)",
                "center = np.asarray(an.frame.center)",
            )
        ],
        ("tests/test_part_analysis.py", "-k", "match"),
        "the search's centre shift compares a part's centre in other units",
    ),
    # session 8: the schedule cache on the Key, the sliced part operator, the longest edges
    _m(
        "schedule cache: token ignored",
        "core/keys.py",
        [
            (
                "return None if rows is None else rows.get(token)",
                "return None if rows is None else next(iter(rows.values()))",
            )
        ],
        ("tests/test_keys.py", "-k", "built_once"),
        "a key's rows of one schedule version are served for another",
    ),
    _m(
        "parts: sliced operator keeps the scene's numbering",
        "detection/part_analysis.py",
        [("local[senders[rows]].astype(np.int32),", "senders[rows].astype(np.int32),")],
        ("tests/test_scene_speed.py",),
        "a part's operator rows point at scene vertex numbers, not the part's",
    ),
    _m(
        "candidates: two edges of three",
        "detection/candidates.py",
        [
            (
                "    for k in range(3):\n        a, b = corner[k], corner[k - 1]",
                "    for k in range(2):\n        a, b = corner[k], corner[k - 1]",
            )
        ],
        ("tests/test_scene_speed.py",),
        "a face's longest edge misses one of its edges",
    ),
    # session 9: the local carrier's edge scale and rim
    _m(
        "local: edge scale ignored",
        "carriers/local_units.py",
        [("    if settings.edge_scale > 0:", "    if False:")],
        ("tests/test_local_scale.py", "-k", "edge_rho"),
        "rho falls back to the area, which a crop changes",
    ),
    _m(
        "local: rim from edges of two faces",
        "carriers/local_units.py",
        [("once = code[count == 1]", "once = code[count <= 2]")],
        ("tests/test_local_scale.py", "-k", "boundary"),
        "every vertex is called a boundary vertex",
    ),
    _m(
        "local: rim leaks into the local mean",
        "carriers/local_samples.py",
        [
            (
                "dn = np.where(keep, np.asarray(d, np.float64)[:n], 0.0)",
                "dn = np.asarray(d, np.float64)[:n]",
            )
        ],
        ("tests/test_local_scale.py", "-k", "rim_left"),
        "the rim's outlying residuals reach the kept vertices through S d",
    ),
    _m(
        "local: rim kept valid",
        "carriers/local_samples.py",
        [("valid = valid & ~np.pad(rim, (0, len(valid) - n))", "valid = valid")],
        ("tests/test_local_scale.py", "-k", "rim_left"),
        "the rim's vertices stay in the statistics",
    ),
    # session 9: the pair's self-check
    _m(
        "pair: surface self-check ignored",
        "carriers/pair_embed.py",
        [
            ("        if alone_z < min_surface_z:", "        if False:"),
            ("            if surface_z < min_surface_z:", "            if False:"),
        ],
        ("tests/test_surface_search.py", "-k", "self_check"),
        "a mesh that does not take the surface mark keeps the weakened interval mark",
    ),
    # session 10: the pair as the default
    _m(
        "default: the surface parts' evidence dropped",
        "carriers/pair_affine.py",  # session 13: the default's detector (0.4.0's: default.py)
        [
            (
                "p_parts = np.array([det.p_value] + [h.p_value for h in hits.values()])",
                "p_parts = np.array([det.p_value] + [1.0 for h in hits.values()])",
            )
        ],
        ("tests/test_default_carriers.py", "-k", "remeshing"),
        "a re-meshed copy of a pair-marked mesh is not detected by the default",
    ),
    _m(
        "default: a record's carriers ignored",
        "carriers/records.py",
        [('    if named == ("intervals",):', "    if True:")],
        ("tests/test_default_carriers.py", "-k", "record"),
        "a record naming both marks is tested for the intervals alone",
    ),
    _m(
        "default: the combined p not halved for the winner",
        "carriers/default.py",
        [("WEIGHT = 0.5", "WEIGHT = 0.999")],
        ("tests/test_default_carriers.py", "-k", "k_times"),
        "the combined p-value no longer splits alpha between the carriers",
    ),
    # session 11: the flipped frame from the first frame's sums, the whitened surface mark,
    # the local carrier's smooth residual
    _m(
        "surface speed: the odd bands' half-cell shift dropped",
        "carriers/surface_halves.py",  # session 12: the half-cell sums (session 11's home
        # was regress_flipped's psi_odd in surface_regression.py)
        [
            (
                'out[row, _ROW["k", i, low]] -= 2.0 * kappa * c',
                'out[row, _ROW["k", i, low]] -= 0.0 * kappa * c',
            )
        ],
        ("tests/test_surface_speed.py", "-k", "flipped"),
        "the frame with u2 negated reads the bump out of phase in odd bands",
    ),
    # session 12: the half cells' radii moved to the cell's mean, the merge of near-duplicate
    # candidates
    _m(
        "surface speed: the half cells' means not moved to the cell's",
        "carriers/surface_halves.py",
        [
            (
                "    d_lo, d_hi = mean_lo - mean, mean_hi - mean",
                "    d_lo, d_hi = 0 * mean, 0 * mean",
            )
        ],
        ("tests/test_surface_speed.py", "-k", "half"),
        "each half cell's radius about its own mean: the fit loses the step between halves",
    ),
    _m(
        "surface merge: the larger candidate kept",
        "carriers/surface_search.py",
        [("if sizes[j] >= sizes[i] or", "if sizes[j] <= sizes[i] or")],
        ("tests/test_surface_speed.py", "-k", "merge or sliver"),
        "of two near-duplicate candidates the one with the sliver is tested",
    ),
    _m(
        "surface merge: the area tolerance ignored",
        "carriers/surface_search.py",
        [("if left_out <= area_tol * total and (", "if True and (")],
        ("tests/test_surface_speed.py", "-k", "merge or sliver"),
        "candidates whose areas differ by more than the tolerance are merged",
    ),
    # session 12: the refinement before the surface mark, its gate, the evidence cap
    _m(
        "surface refine: the midpoint off the middle",
        "carriers/surface_refine.py",
        [
            (
                "midpoints = 0.5 * (vertices[edges[cut, 0]] + vertices[edges[cut, 1]])",
                "midpoints = 0.4 * vertices[edges[cut, 0]] + 0.6 * vertices[edges[cut, 1]]",
            )
        ],
        ("tests/test_surface_refine.py", "-k", "hand or function"),
        "the new vertices leave the edge's middle: the pattern depends on the edge's direction",
    ),
    _m(
        "pair refine: the gate admits meshes coarse everywhere",
        "carriers/pair_embed.py",
        [
            (
                "return mean_edge_deg(mesh) <= DEFAULT_MAX_EDGE_DEG / 2",
                "return mean_edge_deg(mesh) <= DEFAULT_MAX_EDGE_DEG",
            )
        ],
        ("tests/test_pair_refine.py", "-k", "spot"),
        "the bundled spot is refined, though a re-mesh at its density cannot carry the bump",
    ),
    _m(
        "surface evidence cap: one-sided",
        "carriers/surface_regression.py",
        [("np.clip(x, -cap, cap)", "np.clip(x, 0.0, cap)")],
        ("tests/test_surface_refine.py", "-k", "evidence_cap"),
        "negative evidence clipped to 0: the null is no longer symmetric",
    ),
    _m(
        "surface affine: the whitened ray in place of the least move",
        "carriers/surface_affine.py",
        [
            (
                "    g = d_w @ frame.matrix.T  # W d_w per row",
                "    return d_w @ np.linalg.inv(frame.matrix).T",
            )
        ],
        ("tests/test_surface_affine.py", "-k", "least"),
        "the whitened displacement mapped back by the longer ray move",
    ),
    _m(
        "solid axes: the simplex's fourth moments without their multiplicities",
        "carriers/solid_axes.py",
        [
            (
                "w[index] = math.prod(math.factorial(index.count(k)) for k in range(3)) / 840.0",
                "w[index] = 1.0 / 840.0",
            )
        ],
        ("tests/test_solid_axes.py", "-k", "box"),
        "every corner tuple weighted alike: not the integral, and other axes",
    ),
    _m(
        "whitened pair: a suspect with other geometry tested by the whole suspect's gap",
        "carriers/pair_affine.py",
        [
            (
                '    return any(c.name not in ("plain", "trimmed") for c in shared[1])',
                "    return False",
            )
        ],
        ("tests/test_pair_affine_parts.py",),
        "a plain-marked model beside other geometry read by the whitened part alone",
    ),
    _m(
        "crop mode: the two parts combined without their weights",
        "carriers/crop.py",
        [
            (
                "combine_p(p_parts, np.asarray(weights[: len(parts)]))",
                "combine_p(p_parts, np.ones(len(parts)))",
            )
        ],
        ("tests/test_crop_mode.py", "-k", "combined"),
        "the crop mode's p not corrected for its two parts: not a bound",
    ),
    _m(
        "crop mode: the many-key path without the local part",
        "carriers/crop.py",
        [
            (
                "        detect_local_many(mesh, keys, local or CROP_LOCAL, params, "
                "params.alpha),\n    ]\n    if smooth is not None:",
                "    ]\n    if False:",
            ),
            (
                "    p, carrier, z, watermarked = _combine(parts, weights, params.alpha)\n"
                "    return parts[0]._replace(",
                "    return parts[0]._replace(",
            ),
            ("        z=z,\n        p_value=p,\n", ""),
            ("        watermarked=watermarked,\n        carrier=carrier,\n", ""),
        ],
        ("tests/test_crop_mode.py", "-k", "many or scan"),
        "detect_many(carriers='crop') and the scan read the pair alone: a crop is lost",
    ),
    _m(
        "crop mode: the staged test's p not corrected for the local part",
        "carriers/crop.py",
        [("        p = pair.p_value / weights[0]\n", "        p = pair.p_value\n")],
        ("tests/test_crop_mode.py", "-k", "combined"),
        "the pair's own p reported for the two-part test: not a bound",
    ),
    _m(
        "crop mode: the staged test skips the local part always",
        "carriers/crop.py",
        [
            (
                "if early and _decided([pair], weights, params.alpha):",
                "if early:",
            )
        ],
        ("tests/test_crop_mode.py", "-k", "staged"),
        "a cropped copy never reaches the local part",
    ),
    _m(
        "crop mode: the fallback without its self-check",
        "carriers/crop_embed.py",
        [("        if not _detected(marked, key, params, marks):", "        if False:")],
        ("tests/test_crop_mode.py", "-k", "fallback"),
        "a local mark that costs the interval mark its detection is kept",
    ),
    _m(
        "crop mode: mm.detect reads the pair alone",
        "carriers/default.py",
        [
            (
                "        found = detect_crop(mesh, key, params, local, smooth=smooth, "
                "search=search, early=True)\n        return found.detection",
                "        return detect_pair_affine(mesh, key, params, search=search)",
            )
        ],
        ("tests/test_crop_mode.py", "-k", "lost"),
        "carriers='crop' in mm.detect without the local part: a crop is lost",
    ),
    _m(
        "crop mode: the record names the interval mark for the local one",
        "carriers/crop_embed.py",
        [
            (
                "    return BaseMark(local_mark_name(local), CROP_REACHES, mark, alone, "
                "after=True)",
                '    return BaseMark("intervals", CROP_REACHES, mark, alone, after=True)',
            )
        ],
        ("tests/test_crop_mode.py", "-k", "layout"),
        "the mark record says intervals, so a detector chosen by it skips the local part",
    ),
    _m(
        "crop mode: the fallback without the local mark",
        "carriers/crop_embed.py",
        [
            (
                "        marked = _local_mark(under, key, local, params, reach, frame)",
                "        marked = under",
            )
        ],
        ("tests/test_crop_mode.py", "-k", "fallback"),
        "a mesh that does not take the surface mark gets no local mark, though its record says so",
    ),
    _m(
        "crop mode: 0.5.0's marks read with today's local settings",
        "carriers/crop.py",
        [
            (
                "    return CROP_MODES[carriers], CROP_SMOOTH_MODES[carriers]",
                '    return CROP_MODES["crop"], CROP_SMOOTH_MODES[carriers]',
            )
        ],
        ("tests/test_crop_mode.py", "-k", "0_5"),
        "carriers='crop-0.5' reads a 0.5.0 crop mark on the wrong units: a crop is lost",
    ),
    _m(
        "records: 0.5.0's local mark taken for today's",
        "carriers/records.py",
        [
            (
                '    if "local" in named:  # 0.5.0\'s crop mode\n        return "crop-0.5"',
                '    if "local" in named:  # 0.5.0\'s crop mode\n        return "crop"',
            )
        ],
        ("tests/test_crop_mode.py", "-k", "layout"),
        "a 0.5.0 record selects today's crop detector, which does not read its mark",
    ),
    _m(
        "crop mode: the smooth part never read",
        "carriers/crop.py",
        [
            (
                "    if smooth is not None and not (early and _decided(parts, weights, "
                "params.alpha)):",
                "    if False:",
            )
        ],
        ("tests/test_crop_smooth.py",),
        "a crop chained with a simplification is lost: no part reads it",
    ),
    _m(
        "cut band: the local part read with the band alone (cut_either ignored)",
        "carriers/local_cut.py",
        [
            (
                "    return [banded] if np.array_equal(plain, banded) else [rim, banded]",
                "    return [banded]",
            )
        ],
        ("tests/test_local_cut.py",),
        "a rim the mesh had when marked is left out: up to 2.7 z lost after a crop",
    ),
    _m(
        "cut band: the two masks not paid for",
        "carriers/local.py",
        [
            (
                "    p = np.minimum(1.0, len(evidence) * p_value_from_z(z))",
                "    p = np.minimum(1.0, len(settings.search_factors) * p_value_from_z(z))",
            )
        ],
        ("tests/test_local_cut.py",),
        "the better of two readings reported without its Bonferroni factor: not a bound",
    ),
    _m(
        "smooth optimiser: no steps taken",
        "carriers/smooth_optimize.py",
        [("        for _ in range(REFRESH):\n", "        for _ in range(0):\n")],
        ("tests/test_smooth_optimize.py",),
        "the crop-chain smooth mark is the rule's again: the chain reads 2-3 z lower",
    ),
    _m(
        "smooth optimiser: the high-pass left out of the matrix form",
        "carriers/smooth_linear.py",
        [
            (
                "    return ev.d_ref[k] + spmv(ev.h_maps[k], spmv(ev.r_map, delta - ev.delta_ref))",
                "    return ev.d_ref[k] + spmv(ev.r_map, delta - ev.delta_ref)",
            )
        ],
        ("tests/test_smooth_optimize.py",),
        "the optimiser's gradient is not the detector's residual's",
    ),
    _m(
        "crop mode: the smooth mark not written",
        "carriers/crop_embed.py",
        [
            (
                "        self.reaches = (*(CROP_SMOOTH_REACHES if smooth is not None else ()), "
                "None)",
                "        self.reaches = (None,)",
            )
        ],
        ("tests/test_crop_smooth.py",),
        "the crop mode writes no smooth mark: the chain is lost",
    ),
    _m(
        "crop mode: the smooth part read with the key itself",
        "carriers/crop.py",
        [
            (
                "        parts.append(detect_local(mesh, smooth_key(key), smooth, params, "
                "params.alpha))",
                "        parts.append(detect_local(mesh, key, smooth, params, params.alpha))",
            )
        ],
        ("tests/test_crop_smooth.py",),
        "the smooth part reads labels its mark was not written with: the chain is lost",
    ),
    _m(
        "records: the smooth mark's record taken for the crop mode's",
        "carriers/records.py",
        [('    if "smooth" in named:', "    if False:")],
        ("tests/test_crop_smooth.py", "-k", "budget"),
        "a crop-chain record selects the crop detector, which does not read the smooth mark",
    ),
    _m(
        "local rho: the edge mean not smoothed over rings",
        "carriers/local_adaptive.py",
        [("    for _ in range(int(rings)):", "    for _ in range(0):")],
        ("tests/test_local_adaptive.py",),
        "rho per vertex from the 1-ring alone: rough over the surface",
    ),
    _m(
        "local kernel: the dense radii's fine and coarse kernels swapped",
        "carriers/local_kernel.py",
        [
            (
                "    kernels = [k for s in range(radii.shape[0]) for k in _kernels(d2, radii[s])]",
                "    kernels = [k for s in range(radii.shape[0]) "
                "for k in _kernels(d2, radii[s])[::-1]]",
            )
        ],
        ("tests/test_local_kernel_dense.py",),
        "the five-factor descriptor's sign flipped: crop-0.5's units all wrong",
    ),
    _m(
        "local smooth: the move against the normal",
        "carriers/local_smooth.py",
        [
            (
                "return np.asarray(vertices, np.float64) + ops.normals * field[:, None]",
                "return np.asarray(vertices, np.float64) - ops.normals * field[:, None]",
            )
        ],
        ("tests/test_local_smooth.py", "-k", "move"),
        "the smooth residual's embedding moves vertices the wrong way",
    ),
]


class Outcome(NamedTuple):
    status: int
    seconds: float
    first_failure: str


def _copy_tree(dest: Path) -> Path:
    """The package, the tests and pyproject.toml in ``dest/repo``; ``dest/shared`` links to
    the shared meshes beside the repository when they exist (tests find them there)."""
    repo = dest / "repo"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(ROOT / "meshmark_jax", repo / "meshmark_jax", ignore=ignore)
    shutil.copytree(ROOT / "tests", repo / "tests", ignore=ignore)
    shutil.copy2(ROOT / "pyproject.toml", repo / "pyproject.toml")
    shared = ROOT.parent / "shared"
    if shared.exists():
        (dest / "shared").symlink_to(shared.resolve(), target_is_directory=True)
    return repo


def _run_tests(repo: Path, tests: tuple[str, ...], timeout: float) -> Outcome:
    env = {**os.environ, "PYTHONPATH": str(repo), "MESHMARK_JAX_CACHE": "off"}
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-rf", "-p", "no:cacheprovider", *tests]
    t0 = time.perf_counter()
    try:
        out = subprocess.run(
            cmd, cwd=repo, env=env, capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired:
        return Outcome(-1, time.perf_counter() - t0, "timed out")
    failed = re.search(r"^FAILED (\S+)", out.stdout, re.MULTILINE)
    first = failed.group(1) if failed else ""
    if out.returncode not in (0, 1):
        first = (out.stdout + out.stderr).strip().splitlines()[-1:] or [""]
        first = first[0][:160]
    return Outcome(out.returncode, time.perf_counter() - t0, first)


def apply(text: str, edits: tuple[tuple[str, str], ...], where: str) -> str:
    """``text`` with every ``(old, new)`` substitution made; each old must occur once."""
    for old, new in edits:
        n = text.count(old)
        if n != 1:
            raise SystemExit(f"{where}: {old!r} occurs {n} times (must be exactly once)")
        text = text.replace(old, new)
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", help="run the mutations whose name contains this (any case)")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument("--timeout", type=float, default=900, help="seconds per pytest run")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/mutation.json")
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a quick check that the script runs: check that every substitution "
        "still applies to the package and that every named test file exists, "
        "write them to --out, run no tests",
    )
    args = ap.parse_args()
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    chosen = [m for m in MUTATIONS if not args.only or args.only.lower() in m.name.lower()]
    if args.list:
        for m in chosen:
            print(f"{m.name:55s} {m.file:14s} {' '.join(m.tests)}")
        return 0
    for m in chosen:  # check every substitution applies before the long part
        apply((ROOT / "meshmark_jax" / m.file).read_text(), m.edits, m.name)
    if args.smoke:
        missing = sorted(
            {t for m in chosen for t in m.tests if t.endswith(".py") and not (ROOT / t).exists()}
        )
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps(
                {"mutations": [m.name for m in chosen], "missing_test_files": missing}, indent=2
            )
            + "\n"
        )
        print(f"{len(chosen)} mutations apply; missing test files: {missing or 'none'}")
        return 1 if missing else 0
    rows, t_all = [], time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="meshmark-mutation-") as tmp:
        repo = _copy_tree(Path(tmp))
        baseline = {}
        for tests in dict.fromkeys(m.tests for m in chosen):
            base = _run_tests(repo, tests, args.timeout)
            baseline[tests] = base
            print(
                f"baseline {' '.join(tests)}: status {base.status} ({base.seconds:.0f} s) "
                f"{base.first_failure}",
                flush=True,
            )
        for i, m in enumerate(chosen, 1):
            path = repo / "meshmark_jax" / m.file
            pristine = path.read_text()
            path.write_text(apply(pristine, m.edits, m.name))
            try:
                got = _run_tests(repo, m.tests, args.timeout)
            finally:
                path.write_text(pristine)
            base_ok = baseline[m.tests].status == 0
            verdict = (
                (
                    "caught"
                    if got.status == 1
                    else "SURVIVED"
                    if got.status == 0
                    else f"error ({got.status})"
                )
                if base_ok
                else "baseline failed"
            )
            rows.append(
                {
                    "mutation": m.name,
                    "file": m.file,
                    "what": m.what,
                    "tests": " ".join(m.tests),
                    "status": got.status,
                    "verdict": verdict,
                    "first_failure": got.first_failure,
                    "seconds": round(got.seconds, 1),
                }
            )
            print(
                f"[{i}/{len(chosen)}] {verdict:8s} {m.name} ({got.seconds:.0f} s) "
                f"{got.first_failure}",
                flush=True,
            )
    load = os.getloadavg()
    record = {
        "rows": rows,
        "seconds": round(time.perf_counter() - t_all, 1),
        "loadavg": [round(x, 2) for x in load],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not args.only:
        args.out.write_text(json.dumps(record, indent=2) + "\n")
    print("\n| mutation | file | tests | failed | first failing test |\n|---|---|---|---|---|")
    for r in rows:
        failed = "yes" if r["verdict"] == "caught" else f"**no** ({r['verdict']})"
        print(
            f"| {r['mutation']} | {r['file']} | `{r['tests']}` | {failed} | "
            f"`{r['first_failure']}` |"
        )
    survivors = [r for r in rows if r["verdict"] != "caught"]
    print(
        f"\n{len(rows) - len(survivors)} of {len(rows)} caught in {record['seconds']:.0f} s "
        f"(load {load[0]:.1f})"
    )
    return 1 if survivors else 0


if __name__ == "__main__":
    sys.exit(main())
