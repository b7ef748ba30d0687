"""The versioned uniform streams of the key schedule: bytes of key material in, uniform
doubles in [0, 1) out, fixed forever for each version (``Params.schedule``).

- ``"v2"`` (the default from release 0.2.0): one extendable-output call per key,

      bytes = SHAKE-256(b"meshmark-jax/schedule/v2" || material)   (FIPS 202)
      u_k = (bytes[8k : 8k + 8] read as a big-endian uint64) >> 11, divided by 2**53

  An XOF's output is a prefix of any longer output of the same input, so a key whose
  schedule needs more uniforms gets the same first ones.
- ``"v1"`` (release 0.1.0, kept so that its marks stay detectable): one HMAC per uniform,

      u_k = (first 8 bytes of HMAC-SHA256(material, b"meshmark-jax/schedule/v1" || k_be64))
            >> 11, divided by 2**53

  about 880 SHA-256 compressions per key, several times slower than v2 on a CPU without
  SHA instructions (benchmarks/RESULTS-speed.md).

Both are built for many keys at once: the words of all keys land in one ``(K, count)`` array
and are mapped to doubles in one NumPy pass.
"""

from __future__ import annotations

import hashlib
import hmac
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .errors import SecretError

__all__ = ["SCHEDULE_DOMAIN", "SCHEDULE_DOMAINS", "THREADED_KEYS", "uniforms"]

#: The domain string of each schedule version's stream.
SCHEDULE_DOMAINS = {"v1": b"meshmark-jax/schedule/v1", "v2": b"meshmark-jax/schedule/v2"}
#: Release 0.1.0's name for the v1 domain.
SCHEDULE_DOMAIN = SCHEDULE_DOMAINS["v1"]


def _hmac_words(material: bytes, count: int) -> np.ndarray:
    """Stream v1's words: the first 8 digest bytes of
    HMAC-SHA256(material, b"meshmark-jax/schedule/v1" || k_be64), k = 0 .. count - 1,
    as ``(count,) >u8``.

    PBKDF2-HMAC-SHA256 with one iteration is, block by block, T_i = HMAC(P, S || INT_be32(i))
    for i = 1, 2, ... (RFC 8018, sec. 5.2), so with S = the domain || 4 zero bytes one
    C call returns the stream from k = 1 on; k = 0 is one plain HMAC.
    """
    if count <= 0:
        return np.empty(0, ">u8")
    domain = SCHEDULE_DOMAINS["v1"]
    raw = hmac.new(material, domain + bytes(8), "sha256").digest()
    if count > 1:
        raw += hashlib.pbkdf2_hmac("sha256", material, domain + bytes(4), 1, dklen=32 * (count - 1))
    return np.frombuffer(raw, ">u8").reshape(count, 4)[:, 0]


#: Keys from which stream v1 hashes on several threads (hashlib releases the GIL).
THREADED_KEYS = 64


def _words_v1(materials: list[bytes], count: int) -> np.ndarray:
    """Stream v1's words of many keys, ``(K, count) uint64`` (one PBKDF2 call per key)."""
    out = np.empty((len(materials), count), np.uint64)

    def fill(rows: range) -> None:
        for i in rows:
            out[i] = _hmac_words(materials[i], count)

    workers = min(4, os.cpu_count() or 1) if len(materials) >= THREADED_KEYS else 1
    if workers == 1:
        fill(range(len(materials)))
    else:
        step = -(-len(materials) // workers)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(
                pool.map(
                    fill,
                    [
                        range(s, min(s + step, len(materials)))
                        for s in range(0, len(materials), step)
                    ],
                )
            )
    return out


def _words_v2(materials: list[bytes], count: int) -> np.ndarray:
    """Stream v2's words of many keys, ``(K, count) >u8`` (a read-only view of the joined
    bytes): one SHAKE-256 call per key, all outputs joined and read as big-endian words."""
    domain = SCHEDULE_DOMAINS["v2"]
    raw = b"".join([hashlib.shake_256(domain + m).digest(8 * count) for m in materials])
    return np.frombuffer(raw, ">u8").reshape(len(materials), count)  # shifts read it natively


_WORDS = {"v1": _words_v1, "v2": _words_v2}


def uniforms(materials: list[bytes], count: int, version: str = "v2") -> np.ndarray:
    """The first ``count`` uniforms of each key's stream ``version``, ``(K, count) float64``.

    Raises:
        SecretError: an unknown version.
    """
    if version not in _WORDS:
        raise SecretError(f"unknown schedule version {version!r} (known: {', '.join(_WORDS)})")
    count = max(int(count), 0)
    if not materials or count == 0:
        return np.empty((len(materials), count), np.float64)
    words = _WORDS[version](list(materials), count)
    return (words >> np.uint64(11)) * 2.0**-53
