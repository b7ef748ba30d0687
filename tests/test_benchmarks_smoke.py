"""Every benchmark script still runs (issue 24): a smoke run of each, or at least ``--help``.

A star import once hid a moved private name and ``benchmarks/sync_feasibility.py`` failed for
weeks, because nothing ran the benchmarks. Here each script in ``SMOKE`` runs its ``--smoke``
mode (the bundled spot mesh, one or two keys, a few steps) in a fresh process from the
repository root, writing to a scratch ``--out``; the test asserts that it exited 0, wrote its
output, and that one number in it is plausible. Every other script in ``benchmarks/`` (those
too slow for a smoke run, and any new one) must at least import and parse ``--help``, which
catches rotten imports.

The processes run two at a time (``WORKERS``) and share one JAX compilation cache, so a kernel
compiled by one script is loaded by the next.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
WORKERS = 2
#: One script's limit (seconds); a smoke run takes 5-40 s on a loaded 2-core machine.
TIMEOUT_S = 300


def _finite(x, lo=-math.inf, hi=math.inf) -> bool:
    return isinstance(x, int | float) and math.isfinite(x) and lo <= x <= hi


def _json(path: Path):
    return json.loads(path.read_text())


def _check_core(out: Path) -> None:
    row = _json(out)[0]
    assert row["detected"] and _finite(row["z"], 3.0)


def _check_sync(out: Path) -> None:
    row = _json(out)[0]
    assert _finite(row["z_unattacked"], 3.0) and _finite(row["null_max_2000"])


def _check_added(out: Path) -> None:
    data = _json(out)
    none = next(r for r in data["rows"] if r["attack"] == "none")
    assert _finite(none["z_on"], 3.0) and data["nulls"]


def _check_tune(out: Path) -> None:
    assert _finite(_json(out)[0]["none"], 3.0)


def _check_cad(out: Path) -> None:
    row = _json(out)["rows"][0]
    assert _finite(row["z"], 3.0) and _finite(row["mrms_pct"], 0.0, 1.0)


def _check_embed(out: Path) -> None:
    report = _json(out)
    assert _finite(report["marked_z"], 3.0) and _finite(report["rows"]["embed_rule"]["best_s"], 0)


def _check_large(out: Path) -> None:
    row = _json(out)["report_error"]["rows"][0]
    assert all(_finite(x, 0.0, 1.0) for x in row["mrms_pct"])


def _check_crop_frame(out: Path) -> None:
    assert "| spot.obj | 10% |" in out.read_text()


def _check_crop_search(out: Path) -> None:
    rows = _json(out)
    assert len(rows) == 2 and _finite(rows[0]["z_plain"], 3.0)


def _check_false_alarm(out: Path) -> None:
    entry = _json(out)["meshes"]["spot.obj"]
    assert _finite(entry["mark_self_check_z"], 3.0)


def _check_fuzz(out: Path) -> None:
    result = _json(out)
    assert result["cases"] == 6 and result["crashes"] == 0


def _check_one_key(out: Path) -> None:
    assert _finite(_json(out)["z"]["none"], 3.0)


def _check_pareto(out: Path) -> None:
    (row,) = _json(out).values()
    # the first strength of the rule (target 0.9, reach 1.5) is the weakest: z ~ 0.5 on spot
    assert _finite(row["z"], -10.0, 50.0) and _finite(row["mrms"], 0.0, 1.0)
    assert out.with_suffix(".png").stat().st_size > 0


def _check_optimize_real(out: Path) -> None:
    (entry,) = _json(out).values()
    assert _finite(entry["rule"]["summary"]["none"]["z"], 3.0)
    assert _finite(entry["rule@budget"]["summary"]["none"]["z"])


def _check_affine(out: Path) -> None:
    spot = _json(out)["spot"]
    library = spot["mrms"][-1]
    assert _finite(library["z"], 3.0) and _finite(library["mrms_pct"], 0.0, 1.0)
    assert spot["false"]["unmarked original"]["n"] == 64


def _check_surface_session7(out: Path) -> None:
    (row,) = _json(out)["rows"]
    first = row["keys"][0]["attacks"]
    assert _finite(first["none"]["z"], 8.0) and _finite(first["remesh-1x"]["z"], 5.0)
    assert first["none"]["null"]["n"] == 200 and _finite(first["none"]["null"]["max_z"], -5, 5)


def _check_surface_session8(out: Path) -> None:
    (row,) = _json(out)["rows"]
    first = row["keys"][0]["attacks"]
    assert _finite(first["none"]["z"], 8.0) and _finite(first["none"]["z_monte_carlo"], 8.0)
    assert first["none"]["null"]["n"] == 200 and _finite(first["none"]["null"]["max_z"], -5, 5)


def _check_surface_pair_s9(out: Path) -> None:
    doc = _json(out)
    unattacked = [r for r in doc["search"]["rows"] if r["attack"] == "none"][0]
    added = [r for r in doc["search"]["rows"] if r["attack"] == "1 triangle"][0]
    assert _finite(unattacked["z_on"], 2.0) and added["z_on"] > added["z_off"]
    (pair,) = doc["pair"]["rows"]
    assert _finite(pair["mrms_pct_pair"], 0.0, 0.1) and "none" in pair["attacks"]
    assert all(r["combined"]["n"] == 50 for r in doc["null"]["rows"])


def _check_submesh(out: Path) -> None:
    (row,) = _json(out).values()
    assert _finite(row["new_z"], 3.0) and _finite(row["new"], 0.0) and row["new_frames"] >= 2


def _check_scene_timing(out: Path) -> None:
    row = _json(out)["2 models (spot.obj)"]
    assert _finite(row["after"]["z"], 3.0) and row["after"]["frames"] > row["before"]["frames"]
    assert _finite(row["ratio_cpu"], 0.0)


def _check_scene_check(out: Path) -> None:
    result = _json(out)
    assert result["detection"]["detected"] == result["detection"]["trials"] >= 2
    assert result["null_totals"]["trials"] >= 200 and result["null_totals"]["p<=0.001"] == 0


def _check_chain_oracle(out: Path) -> None:
    rows = _json(out)["spot"]
    assert rows[0]["attack"] == "unattacked" and _finite(rows[0]["z_own"], 5.0)
    assert _finite(rows[1]["z_oracle"]) and _finite(rows[1]["axis_turn_deg"], 0.0, 1.0)


def _check_axial(out: Path) -> None:
    rows = _json(out)["rows"]
    assert [r["s"] for r in rows] == [1.0, 2.0]
    assert all(_finite(r["z_unattacked"], 3.0) and r["n_intervals"] > 0 for r in rows)


def _check_affine_layout(out: Path) -> None:
    result = _json(out)
    assert all(_finite(r["z"], 3.0) and r["n_intervals"] > 0 for r in result["zcost"])
    edges = result["edges"][0]
    assert edges["area"]["u_rms_deg"] < edges["count"]["u_rms_deg"]  # simplification 50 %
    assert all(r["keys"] == 20 and r["p<=0.01"] <= 3 for r in result["null"])


def _check_affine_switch(out: Path) -> None:
    result = _json(out)
    assert all(_finite(r["z"], 3.0) and r["n_intervals"] > 0 for r in result["size"])
    either = [r for r in result["either"] if "z_either" in r]
    assert all(r["frame_either"].startswith(r["made"] + ": ") for r in either)
    assert all(r["keys"] == 20 and r["p<=0.01"] <= 3 for r in result["either"] if "keys" in r)
    assert all(r["max_abs_dz"] < 1e-3 for r in result["many"])


def _check_local_carrier(out: Path) -> None:
    entry = _json(out)["meshes"]["spot.obj"]
    assert _finite(entry["tpr"][0]["z_global"]) and _finite(entry["tpr"][0]["z_local"])
    assert _finite(entry["null"]["unmarked/none"]["rates"]["0.01"], 0.0, 0.1)


def _check_local_centre(out: Path) -> None:
    summary = _json(out)["meshes"]["spot.obj"]["summary"]
    assert set(summary) == {"0.0", "2.0"}
    assert all(_finite(cell["0.0"]["median"], 1.0) for cell in summary.values())


def _check_local_smooth(out: Path) -> None:
    entry = _json(out)["meshes"]["spot.obj"]
    # the smooth residual after a 50 % simplification: measured 0.995 on spot
    assert _finite(entry["repeat"][0]["corr"], 0.9, 1.0)
    assert all(_finite(r["z"]) and _finite(r["z_true_units"]) for r in entry["mark"])


def _check_pair_selfcheck(out: Path) -> None:
    row = _json(out)["rows"][0]
    # the bundled spot does not take the surface mark: the default mark alone, detected
    assert row["carriers"] == ["intervals"] and row["surface_z_embed"] < 10.0
    assert row["detected"] and row["mrms_pct"] == row["default_mrms_pct"]


def _check_mutation(out: Path) -> None:
    result = _json(out)
    assert result["mutations"] and result["missing_test_files"] == []


def _check_surface_speed(out: Path) -> None:
    row = _json(out)["rows"]["spot.obj"]
    assert row["median_surface_s"] > 0 and row["median_mm_s"] > 0
    assert row["ratio"] == row["median_surface_s"] / row["median_mm_s"]


def _check_default_switch(out: Path) -> None:
    row = _json(out)["rows"][0]
    # the bundled spot does not take the surface mark: mm.embed is the interval mark alone,
    # which is also what embed_pair returns; the default detector finds it
    assert row["same_as_intervals"] and row["same_as_embed_pair"] and row["carrier"] == "intervals"
    assert row["z_intervals_only"] - 0.2 < row["z"] < row["z_intervals_only"]


def _check_stretch_surface(out: Path) -> None:
    rows = {(r["mark"], r["attack"]): r for r in _json(out)["rows"]}
    # each surface mark reads best in its own frame, unattacked (spot: about 4.6 and 5.5)
    assert rows[("affine", "none")]["z_affine"] > rows[("plain", "none")]["z_affine"] + 2.0
    assert rows[("plain", "none")]["z_plain"] > rows[("affine", "none")]["z_plain"] + 2.0
    assert all(_finite(r["mrms_affine"], 0.0, 0.05) for r in rows.values())


def _check_pair_affine(out: Path) -> None:
    rows = {(r["mark"], r["attack"]): r for r in _json(out)["rows"]}
    # the bundled spot takes neither surface mark: both pairs are the interval mark alone,
    # read by both detectors; spot's whitened gap (0.12) puts three parts in the new one
    row = rows[("affine", "none")]
    assert row["carriers_affine"] == ["intervals"] == row["carriers_default"]
    assert row["det_affine"] and row["parts_affine"] == 3
    assert row["z_default"] - 0.3 < row["z_affine"] <= row["z_default"] + 1e-9


def _check_default_affine(out: Path) -> None:
    rows = {r["pair"]: r for r in _json(out)["rows"]}
    assert set(rows) == {"affine"}  # the 0.4.0 pair only with --plain
    none = rows["affine"]["attacks"]["none"]  # the bundled spot: the interval mark alone
    assert rows["affine"]["carriers"] == ["intervals"] and none["p"] <= 1e-6
    assert none["parts"] == 3 and _finite(none["z"], 5.0, 40.0)


def _check_surface_gain(out: Path) -> None:
    rows = {r["mark"]: r for r in _json(out)["rows"]}
    assert set(rows) == {"plain", "evidence"}
    for r in rows.values():  # the decomposition re-reads the detector's own z
        assert abs(r["z_cells"] - r["z"]) < 1e-6 and _finite(r["mrms_pct"], 0.0, 0.05)
        assert _finite(r["cv_c"]) and _finite(r["median_sigma_over_a"], 0.0)


def _check_dilo_surface(out: Path) -> None:
    doc = _json(out)
    # the oracle's ideal mark moves the coefficient by exactly a D; the refined spot takes the
    # mark (z about 15) where the plain one does not (about 4)
    assert abs(doc["diagnose"][0]["ds_ideal_median"] - 1.0) < 1e-6
    rows = {r["variant"]: r for r in doc["attacks"]}
    assert rows["refined"]["none"]["z"] > rows["plain"]["none"]["z"] + 5.0
    assert all(r["n"] == 50 for r in doc["null"])


def _check_default_affine_switch(out: Path) -> None:
    rows = {(r["mark"], r["reader"], r["attack"]): r for r in _json(out)["rows"]}
    # spot11k (whitened gap 0.12): mm.embed writes the whitened pair, read by mm.detect with
    # three parts; 0.4.0's pair by name, read by its own detector with two; the stretch +
    # chain keeps the new mark and loses the old one (smoke: z 12.8 against 0.4)
    new, old = rows[("0.5", "auto", "none")], rows[("0.4", "pair-0.4", "none")]
    assert new["carriers_0.5"] == ["intervals", "surface-affine"] and new["mrms_pct_0.5"] <= 0.02
    assert new["detected"] and new["carrier"] == "surface-affine" and new["parts"] == 3
    assert old["carriers_0.4"] == ["intervals", "surface"] and old["detected"] and old["parts"] == 2
    assert rows[("0.5", "auto", "scale 1.10 + chain")]["detected"]
    assert not rows[("0.4", "pair-0.4", "scale 1.10 + chain")]["detected"]


def _check_pair_affine_speed(out: Path) -> None:
    rows = {r["suspect"]: r for r in _json(out)["rows"]}
    # the bundled spot: three parts (gap 0.12), every call timed and positive
    assert set(rows) == {"marked", "unmarked"} and rows["marked"]["parts"] == 3
    assert all(_finite(t, 0.0) and t > 0 for r in rows.values() for t in r["median_s"].values())


def _check_local_triple(out: Path) -> None:
    doc = _json(out)
    rows = {(r["config"], r["attack"]): r for r in doc["mark"]}
    assert set(rows) == {
        (c, a) for c in ("pair", "triple", "local-pair") for a in ("none", "crop10-x-low")
    }
    for (config, _), r in rows.items():  # each combination is the weighted Bonferroni bound
        share = {"pair": 2.0, "triple": 3.0, "local-pair": 2.0}[config]
        assert abs(r["p"] - min(1.0, share * min(r["p_parts"]))) <= 1e-9 * max(r["p"], 1e-300)
        assert _finite(r["mrms_pct"], 0.0, 0.03)
    assert rows[("triple", "none")]["parts"] == ["intervals", "local", "surface"]
    assert len(doc["null"]) == 8 and all(r["trials"] == 20 for r in doc["null"])


def _check_crop_mode(out: Path) -> None:
    doc = _json(out)
    crop = {r["attack"]: r for r in doc["mark"] if r["config"] == "crop"}
    assert set(crop) == {"none", "crop10-x-low", "simplify50"}
    for r in crop.values():  # the combined p is the weighted Bonferroni bound of the two parts
        bound = min(1.0, 2.0 * min(r["pair_p"], r["local_p"]))
        assert abs(r["p"] - bound) <= 1e-9 * max(r["p"], 1e-300)
    assert crop["none"]["p"] < 1e-6 and crop["none"]["embed_carriers"]
    assert any(r["config"] == "default" for r in doc["mark"])
    assert len(doc["null"]) == 8 and sum(r["trials"] for r in doc["null"]) == 80
    assert all(_finite(r["share_within_t4"], 0.0, 1.0) for r in doc["repeat"])


def _check_local_rho(out: Path) -> None:
    doc = _json(out)
    crops = [r for r in doc["scale"] if r["attack"].startswith("crop")]
    assert len(crops) == 6 and all(_finite(r["median_ratio"], 0.8, 1.2) for r in crops)
    # rho per vertex: unchanged away from the cut where the median moves (spot, y low: 5 %)
    assert all(r["local8"]["p99"] < 1e-9 for r in crops if r["local8"]["far_share"] > 0)
    assert max(abs(r["median_ratio"] - 1.0) for r in crops) > 0.03
    share = {}
    for r in doc["repeat"]:
        assert _finite(r["share_within_t4"], 0.0, 1.0)
        if r["attack"].startswith("crop10"):
            share.setdefault(r["config"], []).append(r["share_within_t4"])
    assert statistics.median(share["local8-g1"]) > 2 * statistics.median(share["global"])
    assert set(doc["time"][0]["median_s"]) == {"global", "local8-g1"}
    mark = _json(out.with_name(out.stem + "-mark.json"))
    assert mark["local_settings"]["local_rho"] == 8
    assert mark["local_settings"]["search_factors"] == [1.0]
    rows = [r for r in mark["mark"] if r["config"] == "crop"]
    assert {r["local_factor"] for r in rows} == {1.0} and rows[0]["p"] < 1e-6
    from meshmark_jax.core.score import p_value_from_z

    one = float(p_value_from_z(rows[0]["local_z"]))  # one factor: no Bonferroni factor 5
    assert abs(rows[0]["local_p"] - one) <= 1e-6 * one
    for r in rows:  # the crop mode's combination: min(1, 2 min(p_pair, p_local))
        bound = min(1.0, 2.0 * min(r["pair_p"], r["local_p"]))
        assert abs(r["p"] - bound) <= 1e-9 * max(r["p"], 1e-300)


def _check_crop_order(path: Path) -> None:
    rows = _json(path)["rows"]
    assert [r["layout"] for r in rows] == [
        "local alone",
        "local then surface",
        "surface then local",
    ]
    for r in rows:
        assert _finite(r["mrms_pct"], 0.0, 0.05) and _finite(r["local_z"])
    assert rows[0]["surface_z"] < 4.0 < rows[2]["surface_z"]  # the surface mark written or not


def _check_crop_speed(out: Path) -> None:
    doc = _json(out)
    assert {r["method"] for r in doc["profile"]} == {"dense", "knots"}
    assert all(r["stages"]["local_evidence"]["s"] > 0 for r in doc["profile"])
    assert all(_finite(s, 0.0) for s in doc["time"][0]["median_s"].values())
    for row in doc["equiv"]:  # the two kernels read the same mark
        assert abs(row["dense"]["local_z"] - row["knots"]["local_z"]) < 0.5
    assert [r["trials"] for r in doc["null"]] == [20] * 4


def _check_crop_tune(out: Path) -> None:
    doc = _json(out)
    rows = {(r["config"], r["attack"]): r for r in doc["mark"]}
    configs = ("t1.5-e0.75-k4-h0.05", "t0.75-e0.375-k2-h0.05")  # the script's SMOKE_CONFIGS
    assert set(rows) == {(c, a) for c in configs for a in ("none", "crop30-x-low")}
    for r in rows.values():  # the crop mode's combination: min(1, 2 min(p_pair, p_local))
        bound = min(1.0, 2.0 * min(r["p_pair"], r["p_local"]))
        assert abs(r["p"] - bound) <= 1e-9 * max(bound, 1e-300)
    # half the interval width: more usable local units on the same mesh (spot: 52 against 41)
    assert rows[(configs[1], "none")]["units_local"] > rows[(configs[0], "none")]["units_local"]
    assert len(doc["null"]) == 2 and all(r["trials"] == 20 for r in doc["null"])


def _check_cut_band(out: Path) -> None:
    doc = _json(out)
    rows = {r["attack"]: r for r in doc["mark"]}
    base, band = (label for label, _ in doc["settings"])
    # the closed spot has no boundary, so no band: the same local z unattacked
    assert _finite(rows["none"][base]["local_z"], 3.0)
    assert abs(rows["none"][band]["local_z"] - rows["none"][base]["local_z"]) < 1e-9
    # at a crop, the band (every loop, one rho) takes vertices and so units out
    crops = [r for a, r in rows.items() if a.startswith("crop")]
    assert crops and all(r[band]["local_units"] < r[base]["local_units"] for r in crops)


#: script -> (its output under the scratch folder, extra arguments, the check of that output)
SMOKE = {
    "crop_mark_order": ("crop_mark_order.json", [], _check_crop_order),
    "core_check": ("core_check.json", [], _check_core),
    "sync_feasibility": ("sync_feasibility.json", [], _check_sync),
    "added_geometry": ("added_geometry.json", [], _check_added),
    "tune_defaults": ("tune_defaults.json", [], _check_tune),
    "bench_cad": ("bench_cad.json", [], _check_cad),
    "bench_embed": ("bench_embed.json", [], _check_embed),
    "bench_large": ("bench_large.json", [], _check_large),
    "crop_frame": ("crop_frame.md", [], _check_crop_frame),
    "crop_search": ("crop_search.json", [], _check_crop_search),
    "false_alarm_study": ("false_alarm.json", [], _check_false_alarm),
    "fuzz_loader": ("fuzz_loader.json", [], _check_fuzz),
    "one_key_attacks": ("one_key_attacks.json", ["spot.obj"], _check_one_key),
    "pareto_real": ("pareto_real.json", [], _check_pareto),
    "optimize_real": (
        "optimize_real.json",
        ["--methods", "rule,rule@budget"],
        _check_optimize_real,
    ),
    "mutation_check": ("mutation.json", [], _check_mutation),
    "affine_frame_study": ("affine_frame_study.json", [], _check_affine),
    "surface_carrier_session7": ("s7.json", ["tpr"], _check_surface_session7),
    "surface_carrier_session8": ("s8.json", ["tpr"], _check_surface_session8),
    "surface_pair_session9": ("s9.json", [], _check_surface_pair_s9),
    "scene_submesh_timing": ("scene_submesh_timing.json", [], _check_submesh),
    "scene_detect_timing": ("scene_detect_timing.json", [], _check_scene_timing),
    "scene_check_s8": ("scene_check_s8.json", [], _check_scene_check),
    "chain_frame_oracle": ("chain_frame_oracle.json", [], _check_chain_oracle),
    "affine_axial_prototype": ("affine_axial_prototype.json", [], _check_axial),
    "local_carrier_study": ("local_carrier_study.json", [], _check_local_carrier),
    "local_centre_study": ("local_centre_study.json", [], _check_local_centre),
    "local_smooth_study": ("local_smooth_study.json", [], _check_local_smooth),
    "local_triple_study": ("local_triple_study.json", [], _check_local_triple),
    "crop_mode_study": ("crop_mode_study.json", [], _check_crop_mode),
    "affine_layout_study": ("affine_layout_study.json", [], _check_affine_layout),
    "stretch_surface_study": (
        "stretch_surface_study.json",
        ["--part", "chain"],
        _check_stretch_surface,
    ),
    "pair_selfcheck": ("pair_selfcheck.json", [], _check_pair_selfcheck),
    "pair_affine_study": ("pair_affine_study.json", [], _check_pair_affine),
    "default_affine_study": ("default_affine_study.json", [], _check_default_affine),
    "pair_affine_speed": ("pair_affine_speed.json", [], _check_pair_affine_speed),
    "surface_gain_study": ("surface_gain_study.json", [], _check_surface_gain),
    "affine_switch_study": ("affine_switch_study.json", [], _check_affine_switch),
    "surface_detect_speed": ("surface_detect_speed.json", [], _check_surface_speed),
    "default_switch": ("default_switch.json", [], _check_default_switch),
    "default_affine_switch": ("default_affine_switch.json", [], _check_default_affine_switch),
    "dilo_surface_study": ("dilo_surface_study.json", [], _check_dilo_surface),
    "crop_tune_study": ("crop_tune_study.json", [], _check_crop_tune),
    "crop_speed_study": ("crop_speed_study.json", [], _check_crop_speed),
    "local_rho_study": ("local_rho_study.json", [], _check_local_rho),
    "cut_band_study": ("cut_band_study.json", ["--settings", "0:4,1:0"], _check_cut_band),
}

#: Scripts with a ``--smoke`` mode too slow for this file: import and ``--help`` only.
HELP_ONLY = {
    "bench_sha256_jax": "its SHA-256 kernel compiles for ~20 s of CPU whatever the input",
    "optimized_experiment": "the optimiser compiles for over a minute of CPU",
    "affine_optimized_chain": "the optimiser compiles for over a minute of CPU",
    "run_experiment": "its smallest study simplifies at five levels a key (not timed here)",
    "bench_cli": "each round is seven fresh CLI processes, two of them compiling everything",
}

SCRIPTS = sorted(p.stem for p in BENCH.glob("*.py"))


def _command(name: str, scratch: Path) -> list[str]:
    if name in SMOKE:
        out, extra, _ = SMOKE[name]
        return [
            sys.executable,
            f"benchmarks/{name}.py",
            *extra,
            "--smoke",
            "--out",
            str(scratch / out),
        ]
    return [sys.executable, f"benchmarks/{name}.py", "--help"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, tuple[subprocess.CompletedProcess, Path]]:
    """Every script's run, ``WORKERS`` at a time: name -> (finished process, scratch folder)."""
    scratch = tmp_path_factory.mktemp("bench-smoke")
    env = dict(
        os.environ,
        PYTHONPATH=str(ROOT),
        MESHMARK_JAX_CACHE="off",
        JAX_COMPILATION_CACHE_DIR=str(scratch / "jax-cache"),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
    )

    def run(name: str):
        cmd = _command(name, scratch)
        try:
            proc = subprocess.run(
                cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=TIMEOUT_S
            )
        except subprocess.TimeoutExpired as exc:
            proc = subprocess.CompletedProcess(cmd, -1, str(exc.stdout), f"timed out: {exc}")
        return name, (proc, scratch)

    # the slowest smoke runs first, so that the pool does not end on one of them alone
    slow = ["added_geometry", "sync_feasibility", "crop_search", "pareto_real"]
    order = [*slow, *(n for n in SMOKE if n not in slow), *(n for n in SCRIPTS if n not in SMOKE)]
    with ThreadPoolExecutor(WORKERS) as pool:
        return dict(pool.map(run, [n for n in order if n in SCRIPTS]))


def _failure(proc: subprocess.CompletedProcess) -> str:
    return (
        f"exit {proc.returncode}: {' '.join(proc.args[1:])}\n{proc.stdout[-2000:]}\n"
        f"{proc.stderr[-3000:]}"
    )


def test_every_script_is_covered() -> None:
    assert set(SMOKE) <= set(SCRIPTS), set(SMOKE) - set(SCRIPTS)
    assert not set(HELP_ONLY) & set(SMOKE)


@pytest.mark.parametrize("name", sorted(SMOKE))
def test_smoke_run(name: str, runs) -> None:
    proc, scratch = runs[name]
    assert proc.returncode == 0, _failure(proc)
    out, _, check = SMOKE[name]
    assert (scratch / out).exists(), f"{name} wrote no {out}\n{_failure(proc)}"
    check(scratch / out)


@pytest.mark.parametrize("name", [n for n in SCRIPTS if n not in SMOKE])
def test_imports_and_help(name: str, runs) -> None:
    proc, _ = runs[name]
    assert proc.returncode == 0, _failure(proc)
    assert "usage:" in proc.stdout
