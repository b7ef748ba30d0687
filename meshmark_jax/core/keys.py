"""Keys and the interval schedule (sec. 3.2).

A ``Key`` holds 32 bytes of key material. Passphrases are stretched with scrypt (a slow,
memory-hard standard KDF), so guessing passphrases to find and strip a mark is expensive;
32 raw bytes are used as they are. The schedule never uses ``jax.random`` (whose streams
have changed between JAX releases) but a stream of uniform doubles in [0, 1) fixed forever
for each schedule version (``Params.schedule``, defined in ``streams``): ``"v2"``, one
SHAKE-256 call per key, the default from release 0.2.0; ``"v1"``, one HMAC-SHA256 per
uniform, the stream of release 0.1.0, kept so that its marks stay detectable.

The schedule draws from the stream in this order: the start theta^k(1) = eps u_0; then for
each step m a label w(m) = +1 if u < 1/2 else -1, and a gap theta_1(m) = eps u. The labelled
interval is [theta^k(m), theta^k(m) + t), the gap after it is labelled 0, and
theta^k(m+1) = theta^k(m) + t + theta_1(m), until pi is covered.

Many keys are built at once (``stack_intervals``): the streams of all keys are cut into one
``(K, count)`` array of words, and the recursion is one running sum over all keys, the same
float64 additions in the same order, so the schedules are bit for bit those of the
step-by-step construction.
"""

from __future__ import annotations

import hashlib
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
from .streams import SCHEDULE_DOMAIN, SCHEDULE_DOMAINS, uniforms

__all__ = [
    "KEY_FILE_HEADER",
    "SCHEDULE_DOMAIN",
    "SCHEDULE_DOMAINS",
    "SCRYPT_SALT",
    "Key",
    "labelled_intervals",
    "LabelledIntervals",
    "Schedule",
    "schedule",
    "stack_intervals",
    "uniform_stream",
]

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

    def __getstate__(self) -> dict:
        # the material only: the schedules kept on the object (``CACHE_ATTRIBUTE``) stay out
        # of pickles, such as the keys a scan sends to its workers
        return {"material": self.material}

    def __setstate__(self, state: dict) -> None:
        object.__setattr__(self, "material", state["material"])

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
            passphrase,
            salt=SCRYPT_SALT,
            n=SCRYPT_N,
            r=SCRYPT_R,
            p=SCRYPT_P,
            maxmem=128 * SCRYPT_R * SCRYPT_N * 2,
            dklen=32,
        )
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
            data = path.read_bytes()
        except OSError as exc:
            raise SecretError(f"{path}: cannot read key file ({exc.__class__.__name__})") from None
        # an editor may have saved the file as UTF-8 with a byte-order mark, or as UTF-16
        for bom, codec in (
            (b"\xef\xbb\xbf", "utf-8"),
            (b"\xff\xfe", "utf-16-le"),
            (b"\xfe\xff", "utf-16-be"),
        ):
            if data.startswith(bom):
                data = data[len(bom) :].decode(codec, errors="replace").encode("ascii", "replace")
                break
        try:
            text = data.decode("ascii").split()
        except UnicodeDecodeError:
            raise SecretError(f"{path}: not a meshmark key file (not ASCII text)") from None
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


def uniform_stream(key: Key, count: int, version: str = "v2") -> np.ndarray:
    """The first ``count`` uniforms in [0, 1) of the key's schedule stream, ``(count,) f64``."""
    return uniform_streams([key], count, version)[0]


def uniform_streams(keys, count: int, version: str = "v2") -> np.ndarray:
    """``uniform_stream`` of many keys, ``(K, count) float64`` (``streams.uniforms``)."""
    return uniforms([Key.from_secret(k).material for k in keys], count, version)


def _boundaries(u: np.ndarray, params: Params) -> np.ndarray:
    """Unclipped interval boundaries ``(K, 2S)`` from streams ``u (K, 2S + 1)``.

    Column 2m is theta^k(m) (the start of labelled interval m), column 2m + 1 is
    theta^k(m) + t (its end before clipping at pi). They are one running sum of
    eps u_0, t, eps u_2, t, eps u_4, ... added left to right, the very float64 additions of
    sec. 3.2's recursion theta^k(m+1) = (theta^k(m) + t) + theta_1(m), so the values are
    bit for bit those of the step-by-step loop.
    """
    steps = (u.shape[1] - 1) // 2
    inc = np.empty((u.shape[0], 2 * steps + 1), np.float64)
    np.multiply(u[:, 0 : 2 * steps + 1 : 2], params.eps, out=inc[:, 0::2])
    inc[:, 1::2] = params.t
    return np.cumsum(inc, axis=1)[:, : 2 * steps]


#: Steps hashed for every key beyond the typical pi / (t + eps / 2): this many standard
#: deviations of the number of steps, plus a constant (a key that needs more is rehashed).
STEP_MARGIN = (6.0, 4)


def likely_intervals(params: Params) -> int:
    """A count of labelled intervals that keys exceed with probability far below 1e-6.

    A schedule takes about pi / (t + eps / 2) steps (the gaps are U(0, eps)); this adds
    ``STEP_MARGIN`` (standard deviations of that count, then a constant). Used to size
    work and shapes; nothing relies on it being a strict bound.
    """
    step = params.t + params.eps / 2
    typical = math.pi / step
    spread = math.sqrt(typical / 12) * params.eps / step
    return int(typical + STEP_MARGIN[0] * spread) + STEP_MARGIN[1]


def _streams_covering_pi(keys, params: Params) -> tuple[np.ndarray, np.ndarray]:
    """Streams ``u (K, 2S + 1)`` long enough that every key's schedule reaches pi, and
    their ``_boundaries``.

    Most keys need about pi / (t + eps / 2) steps, far fewer than the bound
    ``params.max_intervals + 1``: all keys first get that many plus a margin of several
    standard deviations, and the rare key whose schedule falls short gets the full bound.
    """
    materials = [Key.from_secret(k).material for k in keys]
    full = params.max_intervals + 1
    steps = min(full, likely_intervals(params))
    u = uniforms(materials, 1 + 2 * steps, params.schedule)
    bounds = _boundaries(u, params)
    short = np.nonzero(bounds[:, -1] < math.pi)[0]
    if short.size:  # zeros after the end of a finished schedule leave it unchanged
        u_full = np.zeros((len(keys), 1 + 2 * full))
        u_full[:, : u.shape[1]] = u
        u_full[short] = uniforms([materials[i] for i in short], 1 + 2 * full, params.schedule)
        u, bounds = u_full, _boundaries(u_full, params)
    return u, bounds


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

    The partition points are 0, theta^k(1), theta^k(1) + t, theta^k(2), ... clipped at pi,
    up to the first that reaches pi; pieces of zero length (the leading gap when u_0 == 0)
    are dropped. The last labelled interval is clipped at pi.
    """
    params = params or Params()
    u, bounds = _streams_covering_pi([key], params)
    c = bounds[0]
    last = int(np.argmax(c >= math.pi))  # the first boundary at or beyond pi
    points = np.minimum(np.concatenate([[0.0], c[: last + 1]]), math.pi)
    labels = np.zeros(last + 1, np.int8)
    w = np.where(u[0, 1 : 2 * (last // 2) + 2 : 2] < 0.5, 1, -1)
    labels[1::2] = w[: labels[1::2].size]
    s, e = points[:-1], points[1:]
    keep = e > s
    return Schedule(s[keep], e[keep], labels[keep])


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
    return LabelledIntervals(*(a[0] for a in stack_intervals([key], params)))


#: The attribute of a ``Key`` object under which its schedules are kept, one row per
#: ``schedule_token``: set on the object itself (a plain dict entry, far cheaper per key than
#: a weak mapping), so the rows go with the object and no secret is held longer than the
#: caller holds the key. ``Key.__getstate__`` leaves it out of pickles.
CACHE_ATTRIBUTE = "_schedule_rows"


def schedule_token(params: Params) -> tuple:
    """The settings a schedule depends on: its stream version, t and eps (a small hashable
    key, cheaper to hash than the whole ``Params``)."""
    return (params.schedule, params.t_deg, params.eps_deg)


def _cached_row(key: Key, token: tuple):
    rows = key.__dict__.get(CACHE_ATTRIBUTE)
    return None if rows is None else rows.get(token)


def stack_intervals(keys, params: Params | None = None) -> LabelledIntervals:
    """``labelled_intervals`` of many keys stacked on a leading axis ``(K, M)``.

    Built for all keys at once (one hash call per key, then array operations); equal, entry
    for entry, to the labelled pieces of ``schedule`` of each key. The rows of a ``Key``
    object are kept while that object lives, so a caller that tests many meshes against one
    list of keys builds each schedule once. The arrays returned are read-only (they may be
    the very rows kept for the keys).
    """
    params = params or Params()
    keys = [Key.from_secret(k) for k in keys]
    token = schedule_token(params)
    known = [_cached_row(k, token) for k in keys]
    todo = [i for i, row in enumerate(known) if row is None]
    built = _build_intervals([keys[i] for i in todo], params) if todo else None
    if built is not None:  # each new key keeps its row of ``built`` (a block, a row number)
        for a in built:
            a.flags.writeable = False
        for j, i in enumerate(todo):
            keys[i].__dict__.setdefault(CACHE_ATTRIBUTE, {})[token] = (built, j)
        if len(todo) == len(keys):
            return built
    m = params.max_intervals
    out = LabelledIntervals(
        np.empty((len(keys), m), np.float32),
        np.empty((len(keys), m), np.float32),
        np.empty((len(keys), m), np.int32),
    )
    by_block: dict[int, tuple] = {}  # rows gathered block by block, one fancy index each
    for i, row in enumerate(known):
        if row is not None:
            block, j = row
            group = by_block.setdefault(id(block), (block, [], []))
            group[1].append(i)
            group[2].append(j)
    if built is not None:
        by_block[id(built)] = (built, todo, list(range(len(todo))))
    for block, rows, cols in by_block.values():
        for target, source in zip(out, block, strict=True):
            target[rows] = source[cols]
    for a in out:
        a.flags.writeable = False
    return out


#: Keys whose streams are built together: a chunk's working arrays (about 3.5 kB of words
#: and as many doubles per key) stay in cache and their memory is reused, where one pass over
#: 10,000 keys touches 100 MB of fresh pages (measured on 10,000 keys, idle machine: 40 -> 33
#: us per key; chunks of 128-1024 are within noise of each other).
BUILD_CHUNK = 512


def _build_intervals(keys, params) -> LabelledIntervals:
    """The padded labelled intervals ``(K, M)`` of ``keys``, built anew, ``BUILD_CHUNK``
    keys at a time.

    The starts theta^k(m) increase strictly (every step adds t > 0), so the intervals that
    begin below pi, the labelled ones, are a prefix of each row: no compaction is needed,
    and the entries past it are padding.
    """
    big = params.max_intervals
    out = LabelledIntervals(
        np.full((len(keys), big), 4.0, np.float32),
        np.full((len(keys), big), 4.0, np.float32),
        np.zeros((len(keys), big), np.int32),
    )
    for lo in range(0, len(keys), BUILD_CHUNK):
        u, bounds = _streams_covering_pi(keys[lo : lo + BUILD_CHUNK], params)
        rows = slice(lo, lo + u.shape[0])
        m = min(big, bounds.shape[1] // 2)  # no key has more than max_intervals labelled ones
        theta = bounds[:, 0 : 2 * m : 2]  # (k, m) starts theta^k(m)
        outside = theta >= math.pi
        starts, ends, labels = (a[rows, :m] for a in out)
        starts[...] = theta
        np.minimum(bounds[:, 1 : 2 * m : 2], math.pi, out=ends, casting="same_kind")
        labels[...] = 1  # w = +1 if u < 1/2 else -1
        np.copyto(labels, -1, where=u[:, 1 : 2 * m : 2] >= 0.5)
        for a, pad in ((starts, 4.0), (ends, 4.0), (labels, 0)):
            np.copyto(a, pad, where=outside)
    return out
