"""Studies (evaluation/): ROC metrics by hand, the runner in one and two processes, result files."""

import csv
import functools
import io
import json
import math
import random
import sys
import warnings

import numpy as np
import pytest
from scipy.stats import norm

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax import evaluation as ex
from meshmark_jax.cli import main
from meshmark_jax.core.analysis import analyse
from meshmark_jax.detection.detect import IllConditionedAxisWarning, detect_many
from meshmark_jax.evaluation.results import PER_KEY

N_KEYS = 8


def _even_normal(mu, sd, n):
    """A deterministic 'sample' of N(mu, sd^2): the quantiles at (i + 1/2) / n."""
    return mu + sd * norm.ppf((np.arange(n) + 0.5) / n)


# ---------------------------------------------------------------- score metrics, hand cases


def test_identical_samples_give_eer_and_auc_one_half():
    x = np.array([0.3, -1.2, 2.0, 0.7, 0.1, -0.4, 1.5])
    assert ex.empirical_eer(x, x) == pytest.approx(0.5)
    assert ex.auc(x, x) == pytest.approx(0.5)
    g = ex.gaussian_fit_metrics(x, x)
    assert g.eer == pytest.approx(0.5)
    assert g.auc == pytest.approx(0.5)


def test_separated_samples_give_eer_zero_and_auc_one():
    pos, neg = np.arange(10.0, 20.0), np.arange(0.0, 10.0)
    assert ex.empirical_eer(pos, neg) == 0.0
    assert ex.auc(pos, neg) == 1.0
    assert ex.auc(neg, pos) == 0.0


def test_empirical_eer_and_auc_small_hand_case():
    # pos {1, 3}, neg {0, 2}: 3 of the 4 pairs are ordered; at x = 2, FAR = FRR = 1/2.
    pos, neg = np.array([1.0, 3.0]), np.array([0.0, 2.0])
    assert ex.auc(pos, neg) == pytest.approx(0.75)
    assert ex.empirical_eer(pos, neg) == pytest.approx(0.5)
    # pos 9.5..18.5, neg 1..10: only the pair (9.5, 10) is out of order; at x = 10,
    # FAR = P(neg >= 10) = 0.1 and FRR = P(pos < 10) = 0.1.
    pos, neg = np.arange(1.0, 11.0) + 8.5, np.arange(1.0, 11.0)
    assert ex.empirical_eer(pos, neg) == pytest.approx(0.1)
    assert ex.auc(pos, neg) == pytest.approx(0.99)


def test_gaussian_eer_of_two_separated_gaussians():
    # N(0, 1) against N(6, 2): EER = Phi(-6 / 3) = Phi(-2); AUC = Phi(6 / sqrt(5)).
    neg, pos = _even_normal(0.0, 1.0, 4000), _even_normal(6.0, 2.0, 4000)
    g = ex.gaussian_fit_metrics(pos, neg)
    assert g.eer == pytest.approx(norm.cdf(-2.0), rel=0.01)
    assert g.auc == pytest.approx(norm.cdf(6.0 / math.sqrt(5.0)), rel=1e-3)
    assert ex.empirical_eer(pos, neg) == pytest.approx(norm.cdf(-2.0), abs=0.002)
    # TPR at FAR 1e-3: threshold 3.09 -> Phi((6 - 3.09) / 2)
    assert g.tpr[1e-3] == pytest.approx(norm.cdf((6.0 - norm.isf(1e-3)) / 2.0), rel=0.01)


def test_gaussian_eer_in_log10_when_far_below_double_range():
    neg, pos = _even_normal(0.0, 1.0, 1000), _even_normal(80.0, 1.0, 1000)
    g = ex.gaussian_fit_metrics(pos, neg)
    assert g.log10_eer == pytest.approx(norm.logcdf(-40.0) / math.log(10), rel=0.01)
    assert g.log10_eer < -300


def test_tpr_at_far_needs_enough_negatives():
    neg = np.arange(100.0)
    pos = np.array([50.0, 98.5, 99.5, 200.0])
    assert ex.tpr_at_far(pos, neg, 1e-3) is None  # 100 negatives cannot resolve 1e-3
    # FAR 1e-2: one negative (99) may pass; threshold is 98 -> 98.5, 99.5, 200 pass.
    assert ex.tpr_at_far(pos, neg, 1e-2) == pytest.approx(0.75)


def test_axis_angle_is_sign_insensitive():
    a = np.array([1.0, 0.0, 0.0])
    b = np.array([math.cos(0.01), math.sin(0.01), 0.0])
    assert ex.axis_angle_deg(a, b) == pytest.approx(math.degrees(0.01), rel=1e-9)
    assert ex.axis_angle_deg(a, -b) == pytest.approx(math.degrees(0.01), rel=1e-9)
    assert ex.axis_angle_deg(a, a) == 0.0


# ---------------------------------------------------------------- padded analysis


@pytest.mark.parametrize(
    "params",
    [mm.Params(), mm.Params.paper(), mm.Params(operator="ball")],
    ids=["default", "paper", "ball"],
)
def test_padded_analysis_detects_like_the_plain_one(spot_marked, params):
    attacked = attacks.simplify(spot_marked, 0.3)
    keys = [1234, 99]
    plain = analyse(attacked, params)
    padded = analyse(attacked, params, pad=True)
    n = attacked.n_vertices
    assert padded.theta.shape[0] > n  # it was padded
    assert not np.any(np.asarray(padded.valid)[n:])
    assert ex.axis_angle_deg(plain.frame.axis, padded.frame.axis) < 1e-3
    np.testing.assert_allclose(np.asarray(padded.theta)[:n], np.asarray(plain.theta), atol=1e-4)
    a, b = detect_many(plain, keys, params), detect_many(padded, keys, params)
    np.testing.assert_allclose(b.z, a.z, atol=0.05)
    np.testing.assert_array_equal(b.n_intervals, a.n_intervals)


# ---------------------------------------------------------------- the experiment


@pytest.fixture(scope="module")
def small_result(spot):
    specs = [("none", 0, None), ("quadric", 30, functools.partial(attacks.simplify, ratio=0.3))]
    return ex.run_experiment(
        spot,
        n_keys=N_KEYS,
        attacks=specs,
        seed=3,
        workers=1,
        progress=False,
        mrms_every=4,
        mrms_samples=5000,
        mesh_name="spot",
    )


def test_result_structure(small_result):
    r = small_result
    assert r.attacks == [("none", 0), ("quadric", 30)]
    for name in ("z_right", "z_wrong", "ratio_right", "ratio_wrong", "axis_drift_deg"):
        assert r.per_key[name].shape == (N_KEYS, 2)
        assert np.all(np.isfinite(r.per_key[name]))
    assert np.isfinite(r.per_key["mrms_pct"]).sum() == 2  # keys 0 and 4
    assert r.errors == []
    assert [s["label"] for s in r.summary] == ["none", "quadric 30"]
    none = r.summary[0]
    # unattacked: the correct key is found, a wrong key sits near the null
    assert none["detection_rate"] == 1.0
    assert none["z_right_mean"] > 5.0
    assert abs(none["z_wrong_mean"]) < 2.0
    assert none["auc_empirical"] == 1.0 and none["eer_empirical"] == 0.0
    assert none["log10_eer_gauss"] < -3
    assert none["axis_drift_deg_mean"] == 0.0  # nothing moved
    assert r.summary[1]["axis_drift_deg_mean"] > 0.0
    assert 0 < none["embed_mrms_pct_mean"] < 0.1
    assert none["tpr_at_1e-3_empirical"] is None  # 8 wrong keys cannot resolve 1e-3
    # the marked mesh is what gets attacked: the unattacked z equals a direct detection
    key = ex.experiment_keys(3, N_KEYS)[0][1]
    # the experiments study the interval mark (evaluation.runner)
    spot = mm.load_mesh(mm.bundled_mesh_path())
    direct = mm.detect(mm.embed(spot, key, carriers="intervals"), key, carriers="intervals")
    assert r.per_key["z_right"][1, 0] == pytest.approx(direct.z, abs=0.05)
    assert "quadric 30" in r.table()


def test_reproducible_from_seed(spot, small_result):
    specs = [("none", 0, None), ("quadric", 30, functools.partial(attacks.simplify, ratio=0.3))]
    again = ex.run_experiment(
        spot, n_keys=N_KEYS, attacks=specs, seed=3, workers=1, progress=False, mrms_every=0
    )
    for name in ("z_right", "z_wrong", "ratio_right", "axis_drift_deg", "n_vertices"):
        np.testing.assert_array_equal(again.per_key[name], small_result.per_key[name])
    other = ex.run_experiment(
        spot, n_keys=3, attacks=specs[:1], seed=4, workers=1, progress=False, mrms_every=0
    )
    assert not np.array_equal(
        other.per_key["z_right"][:, 0], small_result.per_key["z_right"][:3, 0]
    )


def test_keys_follow_the_seed_rule():
    right, wrong = ex.experiment_keys(2, 5)
    assert right == [2_000_000 + k for k in range(5)]
    assert wrong == [2_000_005 + k for k in range(5)]


def test_write_outputs(small_result, tmp_path):
    paths = small_result.write(tmp_path)
    assert paths["roc"].stat().st_size > 5000
    assert paths["roc"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(paths["json"].read_text())
    assert data["config"]["n_keys"] == N_KEYS and len(data["summary"]) == 2
    rows = paths["keys"].read_text().strip().splitlines()
    assert len(rows) == 1 + N_KEYS * 2
    assert rows[0].startswith("key_index,attack,level")
    summary = paths["summary"].read_text().strip().splitlines()
    assert len(summary) == 3 and "log10_eer_gauss" in summary[0]
    back = ex.ExperimentResult.load(tmp_path)
    _assert_same_per_key(back, small_result)


def _assert_same_per_key(back, result):
    assert back.attacks == [tuple(a) for a in result.attacks]
    assert back.config == json.loads(json.dumps(result.config))
    for name in PER_KEY:  # every per-key array comes back, NaN where it was NaN
        want = result.per_key[name]
        assert back.per_key[name].shape == want.shape, name
        np.testing.assert_array_equal(np.isnan(back.per_key[name]), np.isnan(want), name)
        np.testing.assert_allclose(back.per_key[name], want, rtol=2e-3, err_msg=name)


def test_load_reads_rows_in_any_order(small_result, tmp_path):
    paths = small_result.write(tmp_path, plot=False)
    lines = paths["keys"].read_text().splitlines()
    body = lines[1:]
    random.Random(0).shuffle(body)
    paths["keys"].write_text("\n".join([lines[0], *body]) + "\n")
    back = ex.ExperimentResult.load(tmp_path)
    _assert_same_per_key(back, small_result)
    rows = list(csv.DictReader(io.StringIO(paths["keys"].read_text())))
    bad = [dict(rows[0], attack="unknown")] + rows[1:]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(bad)
    paths["keys"].write_text(buf.getvalue())
    with pytest.raises(mm.MeshmarkError, match="unknown attack level"):
        ex.ExperimentResult.load(tmp_path)


def test_two_workers_give_the_one_process_result(spot, small_result):
    """workers=2: spawned processes, each block's keys, the same numbers as in-process."""
    specs = [("none", 0, None), ("quadric", 30, functools.partial(attacks.simplify, ratio=0.3))]
    before = list(warnings.filters)
    two = ex.run_experiment(
        spot, n_keys=3, attacks=specs, seed=3, workers=2, progress=False, mrms_every=0
    )
    assert two.config["workers"] == 2
    for name in ("z_right", "ratio_right", "wm_right", "n_vertices"):  # same correct keys
        np.testing.assert_array_equal(
            two.per_key[name], small_result.per_key[name][:3], err_msg=name
        )
    assert warnings.filters == before


def test_the_caller_warning_filters_are_left_alone(spot):
    """The runner silences the ill-conditioned-axis warning only while it runs."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", IllConditionedAxisWarning)
        before = list(warnings.filters)
        ex.run_experiment(
            spot, n_keys=2, attacks=[("none", 0, None)], workers=1, progress=False, mrms_every=0
        )
        assert warnings.filters == before


def test_cli_experiment_without_matplotlib(spot_path, tmp_path, capsys, monkeypatch):
    """A plain install (no matplotlib): the table is printed, the hint given, status 0."""
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib fails
    out = tmp_path / "study"
    code = main(
        [
            "experiment",
            str(spot_path),
            "--keys",
            "2",
            "--workers",
            "1",
            "--mrms-every",
            "0",
            "--quiet",
            "--out",
            str(out),
        ]
    )
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert "quadric 50" in printed.out and "log10 EER" in printed.out
    assert "meshmark-jax[plots]" in printed.out
    assert (out / "summary.csv").exists() and not (out / "roc.png").exists()


def test_presets_and_bad_inputs(spot):
    paper = ex.paper_attacks(("quadric", "vtk"))
    assert [(n, lv) for n, lv, _ in paper][:3] == [("none", 0), ("quadric", 15), ("quadric", 30)]
    assert len(paper) == 1 + 2 * 4
    bench = ex.benchmark_attacks()
    names = {n for n, _, _ in bench}
    assert {"none", "noise", "smoothing", "quantization", "subdivision", "crop"} <= names
    with pytest.raises(mm.MeshmarkError, match="preset"):
        ex.run_experiment(spot, n_keys=2, attacks="nope", workers=1, progress=False)
    with pytest.raises(mm.MeshmarkError, match="n_keys"):
        ex.run_experiment(spot, n_keys=1, workers=1, progress=False)
    with pytest.raises(mm.MeshmarkError, match="simplifier"):
        ex.paper_attacks(("decimate",))


def test_a_failing_attack_is_recorded_not_fatal(spot):
    def broken(mesh):
        raise RuntimeError("boom")

    r = ex.run_experiment(
        spot,
        n_keys=2,
        attacks=[("none", 0, None), ("broken", 1, broken)],
        workers=1,
        progress=False,
        mrms_every=0,
    )
    assert len(r.errors) == 2 and "RuntimeError: boom" in r.errors[0]
    assert np.all(np.isnan(r.per_key["z_right"][:, 1]))
    assert np.all(np.isfinite(r.per_key["z_right"][:, 0]))
    assert r.summary[1]["n_keys"] == 0 and r.summary[1]["detection_rate"] is None
