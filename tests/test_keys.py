"""Key derivation and the interval schedule: golden vectors and the rules of sec. 3.2."""

import hashlib
import hmac
import math
import os
import stat

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax import keys as keys_module
from meshmark_jax.keys import labelled_intervals, stack_intervals, uniform_stream, uniform_streams

RAW = bytes(range(32))


def test_golden_uniform_stream_and_its_documented_construction():
    got = uniform_stream(mm.Key(RAW), 3)
    assert got.tolist() == [0.24911953227628536, 0.504816623036153, 0.7662435763775577]
    for k, u in enumerate(got):  # the construction stated in keys.py, recomputed here
        digest = hmac.new(RAW, b"meshmark-jax/schedule/v1" + k.to_bytes(8, "big"),
                          hashlib.sha256).digest()
        assert u == (int.from_bytes(digest[:8], "big") >> 11) / 2**53


def test_golden_schedule():
    s = mm.schedule(mm.Key(RAW), mm.Params(t_deg=1.4, eps_deg=1.4))
    assert len(s.starts) == 176 and int(np.count_nonzero(s.labels)) == 88
    np.testing.assert_array_equal(s.labels[:8], [0, -1, 0, -1, 0, -1, 0, 1])
    np.testing.assert_allclose(s.starts[:4], [0.0, 0.006087138496949249, 0.03052174802486986,
                                              0.0492446106169329], rtol=0, atol=1e-15)


def test_golden_passphrase_and_fingerprint():
    key = mm.Key.from_secret("correct horse battery staple")
    assert key.material.hex() == (
        "58d9f1ce9ab02cfa8457e3f3a4a833ad901ccc57589b0d17551e19a29d80e505")
    assert key.material == hashlib.scrypt(b"correct horse battery staple",
                                          salt=b"meshmark-jax/passphrase/v1", n=2**15, r=8,
                                          p=1, maxmem=2**26, dklen=32)
    assert mm.Key.from_secret(7).fingerprint == "75876cf4c0189076"


@pytest.mark.parametrize("params", [mm.Params(), mm.Params.paper(),
                                    mm.Params(t_deg=0.5, eps_deg=0.2)])
@pytest.mark.parametrize("secret", [0, 99, "pass", RAW])
def test_schedule_follows_section_3_2(secret, params):
    s = mm.schedule(secret, params)
    assert s.starts[0] == 0.0 and s.ends[-1] == pytest.approx(math.pi)
    np.testing.assert_array_equal(s.starts[1:], s.ends[:-1])  # a partition of [0, pi]
    lab = s.labels != 0
    first = s.starts[lab][0]
    assert 0 <= first < params.eps  # theta^k(1) in [0, eps)
    width = (s.ends - s.starts)[lab]
    assert np.allclose(width[:-1], params.t)  # fixed length t (the last may be clipped)
    gaps = (s.ends - s.starts)[~lab][1:]
    assert np.all(gaps < params.eps) and np.all(gaps >= 0)
    assert set(np.unique(s.labels[lab]).tolist()) <= {-1, 1}
    assert not np.any(lab[1:] & lab[:-1])  # a labelled interval is always followed by a gap
    assert int(lab.sum()) <= params.max_intervals


def test_labels_are_balanced_over_many_keys():
    labels = np.concatenate([mm.schedule(k).labels for k in range(200)])
    frac = np.mean(labels[labels != 0] == 1)
    assert abs(frac - 0.5) < 0.02


def test_padded_intervals_match_schedule():
    params = mm.Params()
    iv = labelled_intervals(5, params)
    s = mm.schedule(5, params)
    k = int(np.count_nonzero(s.labels))
    np.testing.assert_allclose(iv.starts[:k], s.starts[s.labels != 0], rtol=1e-6)
    assert np.all(iv.starts[k:] > math.pi) and np.all(iv.labels[k:] == 0)


def test_key_types_and_secrecy(tmp_path):
    assert mm.Key.from_secret(RAW).material == RAW  # raw 32 bytes taken as they are
    assert mm.Key.from_secret(b"short").material != b"short".ljust(32, b"\0")
    assert mm.Key.from_secret("caf\u00e9") == mm.Key.from_secret("cafe\u0301")  # NFC
    key = mm.Key.from_secret("hunter2")
    assert "hunter2" not in repr(key) and key.material.hex() not in repr(key)
    for bad in ["", b"", -1, 2.5, None, True]:
        with pytest.raises(mm.SecretError):
            mm.Key.from_secret(bad)
    path = key.save(tmp_path / "k.key")
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert mm.Key.from_file(path) == key
    with pytest.raises(mm.SecretError):
        key.save(path)  # never overwrites without force
    (tmp_path / "bad.key").write_text("nonsense")
    with pytest.raises(mm.SecretError):
        mm.Key.from_file(tmp_path / "bad.key")


def _loop_schedule(material: bytes, params):
    """Sec. 3.2 step by step, one HMAC per uniform: the construction of release 0.1.0."""
    t, eps = params.t, params.eps

    def u(k):
        digest = hmac.new(material, b"meshmark-jax/schedule/v1" + k.to_bytes(8, "big"),
                          hashlib.sha256).digest()
        return (int.from_bytes(digest[:8], "big") >> 11) * 2.0**-53

    starts, ends, labels = [0.0], [eps * u(0)], [0]
    theta, m = eps * u(0), 0
    while theta < math.pi:
        w = 1 if u(1 + 2 * m) < 0.5 else -1
        gap = eps * u(2 + 2 * m)
        end = min(theta + t, math.pi)
        starts.append(theta), ends.append(end), labels.append(w)
        if end < math.pi:
            starts.append(end), ends.append(min(end + gap, math.pi)), labels.append(0)
        theta, m = theta + t + gap, m + 1
    s, e, lab = np.array(starts), np.array(ends), np.array(labels, np.int8)
    keep = e > s
    return s[keep], e[keep], lab[keep]


EDGE_PARAMS = [mm.Params(), mm.Params.paper(), mm.Params(t_deg=179.0, eps_deg=179.0),
               mm.Params(t_deg=0.05, eps_deg=0.01), mm.Params(t_deg=3.0, eps_deg=100.0),
               mm.Params(t_deg=90.0, eps_deg=0.001)]  # fmt: skip


@pytest.mark.parametrize("params", EDGE_PARAMS, ids=lambda p: f"t{p.t_deg}-eps{p.eps_deg}")
def test_bulk_schedules_equal_the_step_by_step_loop_bit_for_bit(params):
    secrets_ = [bytes(32), b"\xff" * 32, RAW] + [i.to_bytes(32, "big") for i in range(60)]
    keys = [mm.Key(s) for s in secrets_]
    iv = stack_intervals(keys, params)
    assert iv.starts.shape == (len(keys), params.max_intervals)
    for i, material in enumerate(secrets_):
        s, e, lab = _loop_schedule(material, params)
        got = mm.schedule(keys[i], params)
        for a, b in zip(got, (s, e, lab), strict=True):
            assert a.dtype == b.dtype and np.array_equal(a, b)
        sel = lab != 0
        n = int(sel.sum())
        np.testing.assert_array_equal(iv.starts[i, :n], s[sel].astype(np.float32))
        np.testing.assert_array_equal(iv.ends[i, :n], e[sel].astype(np.float32))
        np.testing.assert_array_equal(iv.labels[i, :n], lab[sel])
        assert np.all(iv.starts[i, n:] == 4.0) and np.all(iv.labels[i, n:] == 0)


def test_bulk_stream_matches_hmac_and_covers_keys_needing_the_full_bound(monkeypatch):
    keys = [mm.Key(i.to_bytes(32, "big")) for i in range(100)]  # threaded from 64 keys up
    u = uniform_streams(keys, 7)
    for i in (0, 63, 99):
        np.testing.assert_array_equal(u[i], uniform_stream(keys[i], 7))
        for k in (0, 1, 6):
            digest = hmac.new(keys[i].material, b"meshmark-jax/schedule/v1"
                              + k.to_bytes(8, "big"), hashlib.sha256).digest()
            assert u[i, k] == (int.from_bytes(digest[:8], "big") >> 11) / 2**53
    # without the margin about half the keys fall short of pi and are hashed again in full
    params = mm.Params()
    monkeypatch.setattr(keys_module, "STEP_MARGIN", (0.0, 0))
    iv = stack_intervals(keys, params)
    for i in range(100):
        s, e, lab = _loop_schedule(keys[i].material, params)
        np.testing.assert_array_equal(iv.labels[i, : int(np.count_nonzero(lab))], lab[lab != 0])


def test_schedules_of_live_keys_are_built_once_and_dropped_with_them(monkeypatch):
    import gc

    keys = [mm.Key(bytes([7]) * 31 + bytes([i])) for i in range(5)]
    first = stack_intervals(keys)
    built = []
    real = keys_module._build_intervals
    monkeypatch.setattr(keys_module, "_build_intervals",
                        lambda ks, *rest: built.append(len(ks)) or real(ks, *rest))  # fmt: skip
    again = stack_intervals(keys + [mm.Key(bytes(31) + b"\x63")])
    assert built == [1]  # only the new key is built
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b[:5])
    stack_intervals(keys, mm.Params.paper())
    assert built == [1, 5]  # another Params is another schedule
    held = len(keys_module._INTERVALS)
    del keys
    gc.collect()
    assert len(keys_module._INTERVALS) <= held - 5
