"""A bit-exact SHA-256 of the schedule stream in JAX, against PBKDF2 and the hashlib floor.

    python benchmarks/bench_sha256_jax.py 1000 439     # keys, uniforms per key

The stream is HMAC-SHA256(material, SCHEDULE_DOMAIN || k_be64), first 8 bytes (keys.py). Per
key the inner and outer HMAC states after the padded key block are computed on the host
(plain Python integers: slow, and not timed in the "jax" row); the counter block's message
schedule is the same for every key and is computed once; the 64 rounds of each of the two
remaining compressions run over keys x counters in a ``fori_loop`` unrolled 8 times. Sampled
outputs are checked against ``hmac``. Prints the compile time, the best of three runs, and,
in the same process, PBKDF2 (what ``keys`` uses) and hashlib's SHA-256 over as many blocks.
A prototype kept for the measurement in RESULTS-speed.md, not library code.
"""

import argparse
import hashlib
import hmac
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

DOMAIN = b"meshmark-jax/schedule/v1"
K = np.array(
    [
        0x428A2F98,
        0x71374491,
        0xB5C0FBCF,
        0xE9B5DBA5,
        0x3956C25B,
        0x59F111F1,
        0x923F82A4,
        0xAB1C5ED5,
        0xD807AA98,
        0x12835B01,
        0x243185BE,
        0x550C7DC3,
        0x72BE5D74,
        0x80DEB1FE,
        0x9BDC06A7,
        0xC19BF174,
        0xE49B69C1,
        0xEFBE4786,
        0x0FC19DC6,
        0x240CA1CC,
        0x2DE92C6F,
        0x4A7484AA,
        0x5CB0A9DC,
        0x76F988DA,
        0x983E5152,
        0xA831C66D,
        0xB00327C8,
        0xBF597FC7,
        0xC6E00BF3,
        0xD5A79147,
        0x06CA6351,
        0x14292967,
        0x27B70A85,
        0x2E1B2138,
        0x4D2C6DFC,
        0x53380D13,
        0x650A7354,
        0x766A0ABB,
        0x81C2C92E,
        0x92722C85,
        0xA2BFE8A1,
        0xA81A664B,
        0xC24B8B70,
        0xC76C51A3,
        0xD192E819,
        0xD6990624,
        0xF40E3585,
        0x106AA070,
        0x19A4C116,
        0x1E376C08,
        0x2748774C,
        0x34B0BCB5,
        0x391C0CB3,
        0x4ED8AA4A,
        0x5B9CCA4F,
        0x682E6FF3,
        0x748F82EE,
        0x78A5636F,
        0x84C87814,
        0x8CC70208,
        0x90BEFFFA,
        0xA4506CEB,
        0xBEF9A3F7,
        0xC67178F2,
    ],
    np.uint32,
)
H0 = np.array(
    [
        0x6A09E667,
        0xBB67AE85,
        0x3C6EF372,
        0xA54FF53A,
        0x510E527F,
        0x9B05688C,
        0x1F83D9AB,
        0x5BE0CD19,
    ],
    np.uint32,
)


def rotr(x, n):
    return (x >> n) | (x << (32 - n))


def np_compress(state, block):
    """One SHA-256 compression on the host: ``state (8,)``, ``block (16,)`` uint32."""
    w = list(block.astype(np.uint64))
    M = 0xFFFFFFFF
    for t in range(16, 64):
        s0 = int(rotr_i(w[t - 15], 7)) ^ int(rotr_i(w[t - 15], 18)) ^ (int(w[t - 15]) >> 3)
        s1 = int(rotr_i(w[t - 2], 17)) ^ int(rotr_i(w[t - 2], 19)) ^ (int(w[t - 2]) >> 10)
        w.append((int(w[t - 16]) + s0 + int(w[t - 7]) + s1) & M)
    a, b, c, d, e, f, g, h = [int(x) for x in state]
    for t in range(64):
        S1 = rotr_i(e, 6) ^ rotr_i(e, 11) ^ rotr_i(e, 25)
        ch = (e & f) ^ (~e & g)
        t1 = (h + S1 + ch + int(K[t]) + int(w[t])) & M
        S0 = rotr_i(a, 2) ^ rotr_i(a, 13) ^ rotr_i(a, 22)
        maj = (a & b) ^ (a & c) ^ (b & c)
        t2 = (S0 + maj) & M
        h, g, f, e, d, c, b, a = g, f, e, (d + t1) & M, c, b, a, (t1 + t2) & M
    return np.array(
        [(x + int(y)) & M for x, y in zip([a, b, c, d, e, f, g, h], state, strict=True)], np.uint32
    )


def rotr_i(x, n):
    x = int(x)
    return ((x >> n) | (x << (32 - n))) & 0xFFFFFFFF


def key_states(material):
    key = material if len(material) <= 64 else hashlib.sha256(material).digest()
    key = key.ljust(64, b"\0")
    ip = np.frombuffer(bytes(b ^ 0x36 for b in key), ">u4").astype(np.uint32)
    op = np.frombuffer(bytes(b ^ 0x5C for b in key), ">u4").astype(np.uint32)
    return np_compress(H0, ip), np_compress(H0, op)


def schedule(w16):
    w = list(w16)
    for t in range(16, 64):
        s0 = rotr(w[t - 15], 7) ^ rotr(w[t - 15], 18) ^ (w[t - 15] >> 3)
        s1 = rotr(w[t - 2], 17) ^ rotr(w[t - 2], 19) ^ (w[t - 2] >> 10)
        w.append(w[t - 16] + s0 + w[t - 7] + s1)
    return w


def rounds(state, kw, unroll):
    # state: tuple of 8 arrays; kw: (64, ...) K[t] + W[t]
    def body(t, s):
        a, b, c, d, e, f, g, h = s
        S1 = rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)
        ch = g ^ (e & (f ^ g))
        t1 = h + S1 + ch + kw[t]
        S0 = rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)
        maj = (a & b) | (c & (a | b))
        return (t1 + S0 + maj, a, b, c, d + t1, e, f, g)

    return jax.lax.fori_loop(0, 64, body, state, unroll=unroll)


@jax.jit
def hmac_words(istate, ostate, counters):
    """First 8 digest bytes ``(Kk, C, 2) uint32`` for states ``(8, Kk)`` and counters ``(C,)``
    (the low word; the high word is 0)."""
    C = counters.shape[0]
    dom = np.frombuffer(DOMAIN, ">u4").astype(np.uint32)
    zeros = jnp.zeros(C, jnp.uint32)
    w16 = (
        [jnp.full(C, x, jnp.uint32) for x in dom]
        + [zeros, counters, jnp.full(C, 0x80000000, jnp.uint32)]
        + [zeros] * 6
        + [jnp.full(C, 768, jnp.uint32)]
    )
    w = schedule(w16)
    kw = jnp.stack(w) + jnp.asarray(K)[:, None]  # (64, C): shared by all keys
    st = tuple(istate[i][:, None] + jnp.zeros((1, C), jnp.uint32) for i in range(8))
    out = rounds(st, kw[:, None, :], 8)
    inner = [o + istate[i][:, None] for i, o in enumerate(out)]  # (Kk, C) digest words
    w16 = (
        inner
        + [jnp.full_like(inner[0], 0x80000000)]
        + [jnp.zeros_like(inner[0])] * 6
        + [jnp.full_like(inner[0], 768)]
    )
    w = schedule(w16)
    kw = jnp.stack(w) + jnp.asarray(K)[:, None, None]
    st = tuple(ostate[i][:, None] + jnp.zeros_like(inner[0]) for i in range(8))
    out = rounds(st, kw, 8)
    return jnp.stack([out[0] + ostate[0][:, None], out[1] + ostate[1][:, None]], -1)


def _clock(label: str, fn, keys: int):
    t = time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t
    print(f"{label}: {wall:.3f} s, {1e6 * wall / keys:.0f} us/key")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("keys", type=int, nargs="?", default=1000, help="keys (default 1000)")
    ap.add_argument(
        "uniforms", type=int, nargs="?", default=439, help="uniforms per key (default 439)"
    )
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: 4 keys, 8 uniforms",
    )
    args = ap.parse_args(argv)
    nk, count = (4, 8) if args.smoke else (args.keys, args.uniforms)
    mats = [hashlib.sha256(b"k%d" % i).digest() for i in range(nk)]
    states = _clock("host key states (Python ints)", lambda: [key_states(m) for m in mats], nk)
    istate = np.stack([s[0] for s in states], 1)
    ostate = np.stack([s[1] for s in states], 1)
    ctr = np.arange(count, dtype=np.uint32)
    r = _clock("jax, first call (compile)", lambda: np.asarray(hmac_words(istate, ostate, ctr)), nk)
    for _ in range(3):
        r = _clock("jax", lambda: np.asarray(hmac_words(istate, ostate, ctr)), nk)
    for i in (0, nk - 1):
        for k in (0, 1, count - 1):
            want = hmac.new(mats[i], DOMAIN + int(k).to_bytes(8, "big"), "sha256").digest()[:8]
            assert want == r[i, k].astype(">u4").tobytes(), (i, k)
    print("bit-exact on the sampled keys and counters")
    _clock(
        "pbkdf2 (keys.py)",
        lambda: [
            hashlib.pbkdf2_hmac("sha256", m, DOMAIN + bytes(4), 1, dklen=32 * (count - 1))
            for m in mats
        ],
        nk,
    )
    data = bytes(64 * nk * 2 * count)
    _clock("sha256 floor", lambda: hashlib.sha256(data).digest(), nk)
    return 0


if __name__ == "__main__":
    sys.exit(main())
