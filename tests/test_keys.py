"""Key derivation and the interval schedule: golden vectors of both schedule versions and the
rules of sec. 3.2."""

import hashlib
import hmac
import math
import os
import stat

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.core import keys as keys_module
from meshmark_jax.core.keys import (
    labelled_intervals,
    stack_intervals,
    uniform_stream,
    uniform_streams,
)

RAW = bytes(range(32))


def test_golden_uniform_stream_v1_and_its_documented_construction():
    got = uniform_stream(mm.Key(RAW), 3, "v1")
    assert got.tolist() == [0.24911953227628536, 0.504816623036153, 0.7662435763775577]
    for k, u in enumerate(got):  # the construction stated in keys.py, recomputed here
        digest = hmac.new(
            RAW, b"meshmark-jax/schedule/v1" + k.to_bytes(8, "big"), hashlib.sha256
        ).digest()
        assert u == (int.from_bytes(digest[:8], "big") >> 11) / 2**53


def _shake_uniforms(material: bytes, count: int) -> list[float]:
    """Stream v2 as keys.py states it: SHAKE-256 over the domain and the material, cut into
    big-endian 64-bit words, each shifted right by 11 and divided by 2**53."""
    raw = hashlib.shake_256(b"meshmark-jax/schedule/v2" + material).digest(8 * count)
    return [(int.from_bytes(raw[8 * k : 8 * k + 8], "big") >> 11) / 2**53 for k in range(count)]


def test_golden_uniform_stream_v2_and_its_documented_construction():
    got = uniform_stream(mm.Key(RAW), 3, "v2")
    assert got.tolist() == [0.4144852195336023, 0.579712582145978, 0.11304019542807253]
    assert got.tolist() == _shake_uniforms(RAW, 3)
    assert uniform_stream(mm.Key(RAW), 3).tolist() == got.tolist()  # v2 is the default
    longer = uniform_stream(mm.Key(RAW), 500, "v2")  # an XOF: a longer stream extends it
    assert longer[:3].tolist() == got.tolist() and longer.tolist() == _shake_uniforms(RAW, 500)
    with pytest.raises(mm.SecretError, match="schedule version"):
        uniform_stream(mm.Key(RAW), 3, "v3")


def test_golden_schedule_v1():
    s = mm.schedule(mm.Key(RAW), mm.Params(t_deg=1.4, eps_deg=1.4, schedule="v1"))
    assert len(s.starts) == 176 and int(np.count_nonzero(s.labels)) == 88
    np.testing.assert_array_equal(s.labels[:8], [0, -1, 0, -1, 0, -1, 0, 1])
    np.testing.assert_allclose(
        s.starts[:4],
        [0.0, 0.006087138496949249, 0.03052174802486986, 0.0492446106169329],
        rtol=0,
        atol=1e-15,
    )


def test_golden_schedule_v2_is_the_default():
    s = mm.schedule(mm.Key(RAW), mm.Params(t_deg=1.4, eps_deg=1.4))
    assert mm.Params().schedule == "v2"
    assert len(s.starts) == 175 and int(np.count_nonzero(s.labels)) == 87
    np.testing.assert_array_equal(s.labels[:8], [0, -1, 0, 1, 0, -1, 0, -1])
    np.testing.assert_allclose(
        s.starts[:4],
        [0.0, 0.010127784494398025, 0.034562394022318636, 0.03732448705856343],
        rtol=0,
        atol=1e-15,
    )
    with pytest.raises(mm.MeshmarkError, match="schedule"):
        mm.Params(schedule="v3")


def test_golden_passphrase_and_fingerprint():
    key = mm.Key.from_secret("correct horse battery staple")
    assert key.material.hex() == (
        "58d9f1ce9ab02cfa8457e3f3a4a833ad901ccc57589b0d17551e19a29d80e505"
    )
    assert key.material == hashlib.scrypt(
        b"correct horse battery staple",
        salt=b"meshmark-jax/passphrase/v1",
        n=2**15,
        r=8,
        p=1,
        maxmem=2**26,
        dklen=32,
    )
    assert mm.Key.from_secret(7).fingerprint == "75876cf4c0189076"


@pytest.mark.parametrize(
    "params", [mm.Params(), mm.Params.paper(), mm.Params(t_deg=0.5, eps_deg=0.2)]
)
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
    """Sec. 3.2 step by step, one uniform at a time: the construction of release 0.1.0 (one
    HMAC per uniform, stream v1) or of 0.2.0 (a SHAKE-256 output, stream v2)."""
    t, eps = params.t, params.eps
    xof = hashlib.shake_256(b"meshmark-jax/schedule/v2" + material).digest(8 * 20_000)

    def u(k):
        if params.schedule == "v2":
            word = xof[8 * k : 8 * k + 8]
        else:
            word = hmac.new(
                material, b"meshmark-jax/schedule/v1" + k.to_bytes(8, "big"), hashlib.sha256
            ).digest()[:8]
        return (int.from_bytes(word, "big") >> 11) * 2.0**-53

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


EDGE_PARAMS = [
    mm.Params(),
    mm.Params.paper(),
    mm.Params(t_deg=179.0, eps_deg=179.0),
    mm.Params(t_deg=0.05, eps_deg=0.01),
    mm.Params(t_deg=3.0, eps_deg=100.0),
    mm.Params(t_deg=90.0, eps_deg=0.001),
]


@pytest.mark.parametrize("version", ["v1", "v2"])
@pytest.mark.parametrize("params", EDGE_PARAMS, ids=lambda p: f"t{p.t_deg}-eps{p.eps_deg}")
def test_bulk_schedules_equal_the_step_by_step_loop_bit_for_bit(params, version):
    params = params.replace(schedule=version)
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
    u = uniform_streams(keys, 7, "v1")
    for i in (0, 63, 99):
        np.testing.assert_array_equal(u[i], uniform_stream(keys[i], 7, "v1"))
        for k in (0, 1, 6):
            digest = hmac.new(
                keys[i].material, b"meshmark-jax/schedule/v1" + k.to_bytes(8, "big"), hashlib.sha256
            ).digest()
            assert u[i, k] == (int.from_bytes(digest[:8], "big") >> 11) / 2**53
    # without the margin about half the keys fall short of pi and are hashed again in full
    monkeypatch.setattr(keys_module, "STEP_MARGIN", (0.0, 0))
    for params in (mm.Params(schedule="v1"), mm.Params()):
        iv = stack_intervals(keys, params)
        for i in range(100):
            s, e, lab = _loop_schedule(keys[i].material, params)
            n = int(np.count_nonzero(lab))
            np.testing.assert_array_equal(iv.labels[i, :n], lab[lab != 0])
            np.testing.assert_array_equal(iv.starts[i, :n], s[lab != 0].astype(np.float32))


def test_schedules_of_live_keys_are_built_once_and_dropped_with_them(monkeypatch):
    import gc
    import pickle
    import weakref

    keys = [mm.Key(bytes([7]) * 31 + bytes([i])) for i in range(5)]
    first = stack_intervals(keys)
    built = []
    real = keys_module._build_intervals
    monkeypatch.setattr(
        keys_module, "_build_intervals", lambda ks, *rest: built.append(len(ks)) or real(ks, *rest)
    )
    again = stack_intervals(keys + [mm.Key(bytes(31) + b"\x63")])
    assert built == [1]  # only the new key is built
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b[:5])
    stack_intervals(keys, mm.Params.paper())
    assert built == [1, 5]  # another Params is another schedule
    # the rows live on the key objects: a pickle leaves them out, and nothing else holds
    # the keys (or their secrets) once the caller drops them
    assert len(pickle.dumps(keys[0])) < 200
    assert pickle.loads(pickle.dumps(keys[0])) == keys[0]
    alive = [weakref.ref(k) for k in keys]
    del keys
    gc.collect()
    assert all(ref() is None for ref in alive)


def test_key_file_saved_with_a_byte_order_mark_is_read(tmp_path):
    key = mm.Key.from_secret(11)
    text = f"meshmark-key-v1 {key.material.hex()}\n"
    (tmp_path / "bom8.key").write_bytes(b"\xef\xbb\xbf" + text.encode("ascii"))
    (tmp_path / "utf16.key").write_bytes(text.encode("utf-16"))  # BOM + little-endian
    assert mm.Key.from_file(tmp_path / "bom8.key") == key
    assert mm.Key.from_file(tmp_path / "utf16.key") == key
    (tmp_path / "latin.key").write_bytes(b"meshmark-key-v1 \xe9\xe9\n")
    with pytest.raises(mm.SecretError, match="not a meshmark key file"):
        mm.Key.from_file(tmp_path / "latin.key")
