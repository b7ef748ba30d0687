"""The mark record: how a mark was made, written beside the marked file.

``meshmark embed`` writes ``<output>.mark.json`` (unless ``--no-record``): the scheme settings
(every ``Params`` field), the package version, the key's public fingerprint (never the
secret), SHA-256 of the input and output files, the UTC time, the embedding method and the
self-check's z and p-value. ``meshmark detect`` reads it (``--record``, or found beside the
suspect) so that a mark is tested with the settings it was made with: a mark embedded with
``--preset paper`` and tested with the defaults reads "not detected", which a record turns
into a reported mismatch.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import math
from pathlib import Path

from .errors import MeshFormatError
from .params import Params

FORMAT = "meshmark-record"
FORMAT_VERSION = 1
SUFFIX = ".mark.json"
#: Params fields that do not change what the detector computes.
EMBED_ONLY = ("target", "reach", "passes", "alpha")


def record_path(mesh_path: str | Path) -> Path:
    """The record beside a mesh file: ``name.ply`` -> ``name.ply.mark.json``."""
    p = Path(mesh_path)
    return p.with_name(p.name + SUFFIX)


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def params_to_dict(params: Params) -> dict:
    """Every ``Params`` field; infinite floats as the string ``"inf"`` (strict JSON)."""
    out = {}
    for k, v in dataclasses.asdict(params).items():
        out[k] = "inf" if isinstance(v, float) and math.isinf(v) else v
    return out


def params_from_dict(values: dict) -> Params:
    """``Params`` from ``params_to_dict``'s output.

    Raises:
        MeshFormatError: a field this version does not know, or a value ``Params`` refuses.
    """
    known = {f.name for f in dataclasses.fields(Params)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise MeshFormatError(
            f"the record has settings this version does not know ({', '.join(unknown)}): "
            "it was written by a newer meshmark"
        )
    fixed = {k: float(v) if v == "inf" else v for k, v in values.items()}
    return Params(**fixed)


def make_record(
    *,
    params: Params,
    key_fingerprint: str,
    method: str,
    input_path: str | Path,
    output_path: str | Path,
    z: float,
    p_value: float,
    n_intervals: int,
    version: str,
    distortion: dict | None = None,
) -> dict:
    """The record of one embedding (a JSON-ready dict)."""
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "meshmark_version": version,
        "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "method": method,
        "key_fingerprint": key_fingerprint,
        "params": params_to_dict(params),
        "input": {"path": str(input_path), "sha256": sha256_file(input_path)},
        "output": {"path": str(output_path), "sha256": sha256_file(output_path)},
        "self_check": {"z": float(z), "p_value": float(p_value), "n_intervals": int(n_intervals)},
        **({"distortion": distortion} if distortion is not None else {}),
    }


def read_record(path: str | Path) -> dict:
    """Load and check a record file.

    Raises:
        MeshFormatError: not a meshmark record (missing, not JSON, wrong format tag).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MeshFormatError(f"{path}: no such record") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MeshFormatError(f"{path}: not a meshmark record ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or "params" not in data:
        raise MeshFormatError(f"{path}: not a meshmark record (no '{FORMAT}' format tag)")
    if not isinstance(data["params"], dict):
        raise MeshFormatError(f"{path}: the record's params are not a mapping")
    return data


def settings_mismatch(recorded: Params, used: Params) -> list[str]:
    """Human-readable differences ``field: recorded -> used`` that change detection.

    Fields that only the embedding uses (``EMBED_ONLY``) and ``alpha`` (the tester's decision
    level) are not mismatches.
    """
    out = []
    for f in dataclasses.fields(Params):
        if f.name in EMBED_ONLY:
            continue
        a, b = getattr(recorded, f.name), getattr(used, f.name)
        if a != b:
            out.append(f"{f.name}: {a!r} recorded, {b!r} used")
    return out
