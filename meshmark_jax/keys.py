"""Keys and the interval schedule (sec. 3.1-3.2).

A ``Key`` holds 32 bytes of key material. Passphrases are stretched with scrypt (a slow,
memory-hard standard KDF), so guessing passphrases to find and strip a mark is expensive;
32 raw bytes are used as they are. The schedule never uses ``jax.random`` (whose streams
have changed between JAX releases) but a construction fixed forever:

    u_k = (first 8 bytes of HMAC-SHA256(material, b"meshmark-jax/schedule/v1" || k_be64)) >> 11
          divided by 2**53,  k = 0, 1, 2, ...

a stream of uniform doubles in [0, 1). The schedule draws from it in this order: the start
theta^k(1) = eps u_0; then for each step m a label w(m) = +1 if u < 1/2 else -1, and a gap
theta_1(m) = eps u. The labelled interval is [theta^k(m), theta^k(m) + t), the gap after it
is labelled 0, and theta^k(m+1) = theta^k(m) + t + theta_1(m), until pi is covered.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import secrets
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .errors import SecretError
from .params import Params

__all__ = [
    "KEY_FILE_HEADER",
    "SCHEDULE_DOMAIN",
    "SCRYPT_SALT",
    "Key",
    "labelled_intervals",
    "LabelledIntervals",
    "Schedule",
    "schedule",
    "stack_intervals",
    "uniform_stream",
]

SCHEDULE_DOMAIN = b"meshmark-jax/schedule/v1"
SCRYPT_SALT = b"meshmark-jax/passphrase/v1"
SCRYPT_N, SCRYPT_R, SCRYPT_P = 2**15, 8, 1
KEY_FILE_HEADER = "meshmark-key-v1"


@dataclass(frozen=True)
class Key:
    """A watermarking key: 32 bytes of material. Its ``repr`` never shows the material."""

    material: bytes = field(repr=False)

    def __post_init__(self):
        if not isinstance(self.material, bytes) or len(self.material) != 32:
            raise SecretError("key material must be exactly 32 bytes")

    def __repr__(self) -> str:
        return f"Key(fingerprint={self.fingerprint})"

    @property
    def fingerprint(self) -> str:
        """A public 16-hex-digit identifier (SHA-256 of the material, truncated)."""
        return hashlib.sha256(b"meshmark-jax/fingerprint/v1" + self.material).hexdigest()[:16]

    @classmethod
    def from_secret(cls, secret: str | bytes | int | Key) -> Key:
        """Derive a key.

        - ``str`` (or ``bytes`` of any length but 32): a passphrase, NFC-normalised,
          stretched with scrypt(N=2^15, r=8, p=1) and a fixed salt.
        - ``bytes`` of length 32: raw key material, used as it is.
        - ``int`` >= 0: 32-byte big-endian material (for experiments; not secret).
        """
        if isinstance(secret, Key):
            return secret
        if isinstance(secret, bool):
            raise SecretError("a key secret cannot be a bool")
        if isinstance(secret, int):
            if secret < 0 or secret >= 2**256:
                raise SecretError("an integer key must lie in [0, 2**256)")
            return cls(secret.to_bytes(32, "big"))
        if isinstance(secret, bytes | bytearray):
            if len(secret) == 32:
                return cls(bytes(secret))
            return cls.from_passphrase(bytes(secret))
        if isinstance(secret, str):
            return cls.from_passphrase(unicodedata.normalize("NFC", secret).encode("utf-8"))
        raise SecretError(f"a key secret must be str, bytes or int, not {type(secret).__name__}")

    @classmethod
    def from_passphrase(cls, passphrase: bytes) -> Key:
        if len(passphrase) == 0:
            raise SecretError("the passphrase is empty")
        material = hashlib.scrypt(
            passphrase, salt=SCRYPT_SALT, n=SCRYPT_N, r=SCRYPT_R, p=SCRYPT_P,
            maxmem=128 * SCRYPT_R * SCRYPT_N * 2, dklen=32,
        )  # fmt: skip
        return cls(material)

    @classmethod
    def random(cls) -> Key:
        """A fresh key from the operating system's CSPRNG."""
        return cls(secrets.token_bytes(32))

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> Key:
        """Read a key file written by ``Key.save`` (``meshmark keygen``)."""
        path = Path(path)
        try:
            text = path.read_text(encoding="ascii").split()
        except (OSError, UnicodeDecodeError) as exc:
            raise SecretError(f"{path}: cannot read key file ({exc.__class__.__name__})") from None
        if len(text) != 2 or text[0] != KEY_FILE_HEADER:
            raise SecretError(f"{path}: not a meshmark key file")
        try:
            material = bytes.fromhex(text[1])
        except ValueError:
            raise SecretError(f"{path}: key file is corrupt") from None
        return cls(material)

    def save(self, path: str | os.PathLike, *, force: bool = False) -> Path:
        """Write the key to a new file readable by its owner only (mode 0600)."""
        path = Path(path)
        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
        try:
            fd = os.open(path, flags, 0o600)
        except FileExistsError:
            raise SecretError(f"{path}: exists (use --force to replace it)") from None
        with os.fdopen(fd, "w", encoding="ascii") as fh:
            fh.write(f"{KEY_FILE_HEADER} {self.material.hex()}\n")
        os.chmod(path, 0o600)
        return path


def uniform_stream(key: Key, count: int) -> np.ndarray:
    """The first ``count`` uniforms in [0, 1) of the key's schedule stream, ``(count,) f64``."""
    out = np.empty(count, np.float64)
    for k in range(count):
        digest = hmac.new(key.material, SCHEDULE_DOMAIN + k.to_bytes(8, "big"), "sha256").digest()
        out[k] = (int.from_bytes(digest[:8], "big") >> 11) * 2.0**-53
    return out


class Schedule(NamedTuple):
    """All intervals partitioning [0, pi] (radians), in order.

    Attributes:
        starts: ``(J,) float64`` interval starts.
        ends: ``(J,) float64`` interval ends (``ends[j] == starts[j + 1]``).
        labels: ``(J,) int8`` l(Theta_j) in {-1, 0, +1}; gaps are 0.
    """

    starts: np.ndarray
    ends: np.ndarray
    labels: np.ndarray


def schedule(key: Key | str | bytes | int, params: Params | None = None) -> Schedule:
    """The key's intervals and labels, exactly as sec. 3.2 builds them.

    The last labelled interval is clipped at pi.
    """
    key = Key.from_secret(key)
    params = params or Params()
    t, eps = params.t, params.eps
    steps = params.max_intervals + 1
    u = uniform_stream(key, 1 + 2 * steps)
    starts, ends, labels = [0.0], [eps * u[0]], [0]
    theta, m = eps * u[0], 0
    while theta < math.pi:
        w = 1 if u[1 + 2 * m] < 0.5 else -1
        gap = eps * u[2 + 2 * m]
        end = min(theta + t, math.pi)
        starts.append(theta), ends.append(end), labels.append(w)
        if end < math.pi:
            g_end = min(end + gap, math.pi)
            starts.append(end), ends.append(g_end), labels.append(0)
        theta, m = theta + t + gap, m + 1
    s, e, lab = np.array(starts), np.array(ends), np.array(labels, np.int8)
    keep = e > s  # drop the empty leading gap when u_0 == 0
    return Schedule(s[keep], e[keep], lab[keep])


class LabelledIntervals(NamedTuple):
    """The labelled intervals only, padded to a static length for ``jit`` (a pytree).

    Attributes:
        starts: ``(M,) float32``, padding entries are 4.0 (> pi, so no vertex falls in them).
        ends: ``(M,) float32``, padding 4.0.
        labels: ``(M,) int32`` in {-1, +1}, padding 0.
    """

    starts: np.ndarray
    ends: np.ndarray
    labels: np.ndarray


def labelled_intervals(key, params: Params | None = None) -> LabelledIntervals:
    """Labelled intervals of ``schedule(key, params)`` padded to ``params.max_intervals``."""
    params = params or Params()
    sch = schedule(key, params)
    sel = sch.labels != 0
    m = params.max_intervals
    starts = np.full(m, 4.0, np.float32)
    ends = np.full(m, 4.0, np.float32)
    labels = np.zeros(m, np.int32)
    k = int(sel.sum())
    starts[:k], ends[:k], labels[:k] = sch.starts[sel], sch.ends[sel], sch.labels[sel]
    return LabelledIntervals(starts, ends, labels)


def stack_intervals(keys, params: Params | None = None) -> LabelledIntervals:
    """``labelled_intervals`` of many keys stacked on a leading axis ``(K, M)``."""
    params = params or Params()
    items = [labelled_intervals(k, params) for k in keys]
    return LabelledIntervals(*(np.stack(col) for col in zip(*items, strict=True)))
