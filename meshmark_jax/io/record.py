"""The mark record: how a mark was made, written beside the marked file, authenticated.

``meshmark embed`` writes ``<output>.mark.json`` (unless ``--no-record``): the scheme settings
(every ``Params`` field), the package version, the key's public fingerprint (never the
secret), SHA-256 of the input and output files, the UTC time, the embedding method, the
self-check's z and p-value, and a MAC. ``meshmark detect`` reads it (``--record``, or found
beside the suspect) so that a mark is tested with the settings it was made with: a mark
embedded with ``--preset paper`` and tested with the defaults reads "not detected", which a
record turns into a reported mismatch.

A record is a JSON file anyone can edit, so it is authenticated with the key:

    mac_key = HMAC-SHA256(key material, b"meshmark-jax/record/v1")
    mac     = HMAC-SHA256(mac_key, canonical JSON of the record without "mac")

the canonical JSON having sorted keys and no whitespace (``canonical_bytes``). ``detect``
holds the key, so it recomputes the MAC (``check_record``) and compares the recorded output
SHA-256 with the suspect file. Only the key's holder can make a record that verifies; the
record never sets the decision level (``alpha`` is the tester's), and one that does not
verify, or describes another file, is reported and not used (docs/threat-model.md).
Records of release 0.1.0 (``format_version`` 1) have no MAC and cannot be verified.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import hmac
import json
import math
from pathlib import Path
from typing import NamedTuple

from ..core.errors import MeshFormatError
from ..core.params import Params

FORMAT = "meshmark-record"
FORMAT_VERSION = 2
#: ``format_version`` 1: release 0.1.0, no MAC; 2: with ``mac``.
KNOWN_VERSIONS = (1, 2)
SUFFIX = ".mark.json"
MAC_DOMAIN = b"meshmark-jax/record/v1"
MAC_FIELD = "mac"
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
    """Every ``Params`` field; infinite floats as the string ``"inf"`` (strict JSON).

    ``frame`` and ``layout`` are written only when they are not the defaults
    (``"similarity"``, ``"angle"``), so that records of default marks stay readable by
    releases before the setting (which refuse fields they do not know); a record without
    them means the default.
    """
    out = {}
    for k, v in dataclasses.asdict(params).items():
        if (k, v) in (("frame", "similarity"), ("layout", "angle")):
            continue
        out[k] = "inf" if isinstance(v, float) and math.isinf(v) else v
    return out


def params_from_dict(values: dict) -> Params:
    """``Params`` from ``params_to_dict``'s output.

    Settings a record leaves out take ``Params``' defaults, except ``schedule``: a record
    without it was written by release 0.1.0, whose marks use the ``"v1"`` key schedule.

    Raises:
        MeshFormatError: not a mapping, a field this version does not know, a value of the
            wrong type, or a value ``Params`` refuses (the message names the field).
    """
    if not isinstance(values, dict):
        raise MeshFormatError("the record's params are not a mapping")
    fields = {f.name: f for f in dataclasses.fields(Params)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise MeshFormatError(
            f"the record has settings this version does not know ({', '.join(unknown)}): "
            "it was written by a newer meshmark"
        )
    fixed = {k: _setting(fields[k], v) for k, v in values.items()}
    if "schedule" in fields:
        fixed.setdefault("schedule", "v1")  # 0.1.0 wrote no schedule: its marks use v1
    try:
        return Params(**fixed)
    except (TypeError, ValueError) as exc:  # MeshmarkError is a ValueError
        raise MeshFormatError(f"the record's settings are not valid: {exc}") from None


def _setting(field: dataclasses.Field, value):
    """One recorded setting, checked against the type of the field's default."""
    kind = type(field.default)
    if kind is float and value == "inf":
        return math.inf
    ok = (
        isinstance(value, (int, float))
        if kind is float
        else isinstance(value, int)
        if kind is int
        else isinstance(value, kind)
    ) and not isinstance(value, bool)
    if not ok:
        raise MeshFormatError(
            f"the record's setting {field.name} = {value!r} is not a {kind.__name__}"
        )
    return float(value) if kind is float else value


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
    output_file: str | Path | None = None,
    objects: list[dict] | None = None,
    carriers: tuple | None = None,
) -> dict:
    """The record of one embedding (a JSON-ready dict, without its MAC: ``sign_record``).

    ``output_file`` is the file whose bytes are hashed as the output (default
    ``output_path``): the staged copy, before it is published under ``output_path``.
    ``objects``: a scene's per-object results (``parts.ObjectResult.to_dict``: name,
    vertices, whether marked, its own z and p-value, why not), listed under ``"objects"``.
    ``carriers``: the marks the embedding wrote (``carriers.default.embed_report``), listed
    under ``"carriers"``; a record without them (0.3 and earlier) holds the interval mark
    alone.
    """
    output_file = output_path if output_file is None else output_file
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "meshmark_version": version,
        "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "method": method,
        "key_fingerprint": key_fingerprint,
        "params": params_to_dict(params),
        "input": {"path": str(input_path), "sha256": sha256_file(input_path)},
        "output": {"path": str(output_path), "sha256": sha256_file(output_file)},
        "self_check": {"z": float(z), "p_value": float(p_value), "n_intervals": int(n_intervals)},
        **({"distortion": distortion} if distortion is not None else {}),
        **({"objects": list(objects)} if objects else {}),
        **({"carriers": list(carriers)} if carriers else {}),
    }


def canonical_bytes(record: dict) -> bytes:
    """The bytes the MAC covers: the record without ``mac``, as JSON with sorted keys and no
    whitespace (so indentation and key order do not matter)."""
    body = {k: v for k, v in record.items() if k != MAC_FIELD}
    return json.dumps(body, sort_keys=True, separators=(",", ":")).encode("utf-8")


def _mac(record: dict, key) -> str:
    mac_key = hmac.new(key.material, MAC_DOMAIN, hashlib.sha256).digest()
    return hmac.new(mac_key, canonical_bytes(record), hashlib.sha256).hexdigest()


def sign_record(record: dict, key) -> dict:
    """``record`` with its ``mac`` (64 hex digits) computed with ``key`` (a ``keys.Key``)."""
    return {**{k: v for k, v in record.items() if k != MAC_FIELD}, MAC_FIELD: _mac(record, key)}


class RecordCheck(NamedTuple):
    """What ``check_record`` found.

    Attributes:
        status: ``"verified"`` (the MAC matches this key), ``"other-key"`` (the record names
            another key's fingerprint: it cannot be verified with this one), ``"bad-mac"``
            (it names this key but the MAC does not match: edited or forged) or
            ``"unsigned"`` (no MAC: written by release 0.1.0, or stripped).
        output_matches: the recorded output SHA-256 equals the suspect file's; None when no
            file was given.
        reason: a sentence saying what is wrong (empty when verified and matching).
    """

    status: str
    output_matches: bool | None
    reason: str

    @property
    def trusted(self) -> bool:
        """Verified with the key and describing this very file."""
        return self.status == "verified" and self.output_matches is not False


def check_record(record: dict, key, suspect: str | Path | None = None) -> RecordCheck:
    """Authenticate ``record`` with ``key`` and compare its output hash with ``suspect``.

    Never raises on a forged or odd record: what is wrong is in the result.
    """
    claimed = record.get("key_fingerprint")
    mac = record.get(MAC_FIELD)
    if claimed != key.fingerprint:
        status = "other-key"
        reason = (
            f"it is of key {claimed}, not {key.fingerprint}, so it cannot be verified with this key"
        )
    elif mac is None:
        status = "unsigned"
        reason = "it has no MAC (written by meshmark 0.1.0, or stripped), so it cannot be verified"
    elif not (isinstance(mac, str) and hmac.compare_digest(mac, _mac(record, key))):
        status = "bad-mac"
        reason = "its MAC does not match this key: it was edited, or not written by this key"
    else:
        status, reason = "verified", ""
    matches = None
    if suspect is not None:
        output = record.get("output")
        recorded = output.get("sha256") if isinstance(output, dict) else None
        matches = recorded == sha256_file(suspect)
        if not matches:
            sentence = (
                "it describes another file (its output SHA-256 is not this file's: the "
                "file was changed or replaced after embedding)"
            )
            reason = f"{reason}; {sentence}" if reason else sentence
    return RecordCheck(status, matches, reason)


def read_record(path: str | Path) -> dict:
    """Load and check a record file (its form only: ``check_record`` authenticates it).

    Raises:
        MeshFormatError: not a meshmark record (missing, not JSON, wrong format tag, a
            format version this release does not know).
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
    version = data.get("format_version")
    if version not in KNOWN_VERSIONS:
        raise MeshFormatError(
            f"{path}: record format version {version!r} is not one of "
            f"{KNOWN_VERSIONS} (written by a newer meshmark?)"
        )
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
