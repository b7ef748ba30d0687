"""One rule for padded array sizes, so that ``jit`` compiles once per size bucket.

``jax.jit`` compiles a function once per distinct array shape. Every length that reaches a
compiled function whole and varies from call to call (the vertices, faces and edges of a
mesh; the valid vertices of the many-key detector; the keys of a small ``detect_many``) is
padded up to a bucket:

    padded_size(n, minimum) = the smallest m * 2**k >= max(n, minimum, 4),  m in {4, 5, 6, 7}

that is, powers of two with three steps between them (..., 512, 640, 768, 896, 1024, 1280,
1536, 1792, 2048, ...): four buckets per octave, at most 25 % padding and about 11 % on
average. Meshes of similar size therefore share one compilation, and so do similar numbers
of keys. Above one chunk, keys are not bucketed but cut into chunks of a fixed size (the
many-key detector, ``batched.DEFAULT_CHUNK``), the last chunk padded, so every key count
from one chunk up runs one compiled function.

Padding never changes a result: padding vertices are invalid, padding faces have zero area,
padding edges zero weight, padding keys are copies of a real key whose rows are dropped.
"""

from __future__ import annotations

#: Multipliers m of the buckets m * 2**k.
STEPS = (4, 5, 6, 7)


def padded_size(n: int, minimum: int = 4) -> int:
    """The bucket of a length ``n``: the smallest m * 2**k >= max(n, minimum, 4), m in 4..7.

    >>> [padded_size(n) for n in (1, 5, 9, 100, 1000, 1001, 1025)]
    [4, 5, 10, 112, 1024, 1024, 1280]
    """
    n = max(int(n), int(minimum), STEPS[0])
    k = n.bit_length() - 3  # n / 2**k lies in [4, 8)
    quantum = 1 << k
    return -(-n // quantum) * quantum
