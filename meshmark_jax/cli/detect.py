"""``meshmark detect``: test a mesh file for a key's mark, with its record's settings if trusted.

A mark record (``--record``, or FILE.mark.json beside FILE) gives the detection settings only
when ``check_record`` authenticates it with the key and its output hash is FILE's; a record
named with ``--record`` is also used for a changed copy (hash differs) and, unverified, when it
is an old unsigned one. Anything else is named in a warning and not used; a named record that
fails is refused (exit 2). The decision level is never the record's: ``--alpha``, the preset's
or the default.

The steps, in order: the key and the mesh are read (``_key``, ``load_mesh``), the record is
found, read and checked (``_record_settings``), the mark is tested (``_run_detection``, again
with the recorded settings when the flags differ from them), the notes are given as warnings
and the verdict printed (``_print_json`` or ``_print_text``).

A file of several objects (glTF nodes, OBJ ``o`` objects or ``g`` groups) is tested whole and
object by object, each in its own frame, combined exactly (``parts.detect_scene``); the
verdict names the object that carries the mark and lists every object's own z.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

from ..core.errors import MeshmarkError
from .common import _key, _params

if TYPE_CHECKING:
    from ..core.keys import Key
    from ..core.params import Params
    from ..detection.detect import Detection
    from ..parts import SceneDetection

__all__ = ["cmd_detect"]

#: How the text report names the part that gave p (``Detection.carrier``).
_MARK_NAMES = {
    "intervals": "interval",
    "surface": "surface",
    "surface-affine": "whitened surface",
    "local": "local",
    "smooth": "smooth",
}


def _local_parts(carriers: str) -> tuple:
    """The names of the parts a crop mode reads beside the pair's (``crop.crop_mode``): the
    local mark, and ``"crop-chain"``'s smooth mark; none for the other modes."""
    from ..carriers.crop import CROP_MODES, crop_mode

    if carriers not in CROP_MODES:
        return ()
    return ("local", "smooth") if crop_mode(carriers)[1] is not None else ("local",)


def _record_file(args) -> Path | None:
    """The record to consider: the one ``--record`` names, else FILE.mark.json when it is
    there (and ``--no-record`` is not given), else None."""
    from ..io.record import record_path

    if args.record is not None:
        return Path(args.record)
    if not args.no_record and record_path(args.file).is_file():
        return record_path(args.file)
    return None


def _record_params(record: dict, record_file: Path, named: bool, notes: list[str]):
    """The record's settings as ``Params``; a bad setting refuses a named record and only
    notes one found beside the file (then None)."""
    from ..core.errors import MeshFormatError
    from ..io.record import params_from_dict

    try:
        return params_from_dict(record["params"])
    except MeshFormatError as exc:
        if named:
            raise MeshFormatError(f"{record_file}: {exc}") from None
        notes.append(f"the record {record_file} is not used: {exc}")
        return None


def _record_settings(
    args, key: Key, notes: list[str]
) -> tuple[Params | None, dict | None, Path | None]:
    """Find, read and check the record (see the module docstring for when it is used).

    Returns:
        ``(recorded, info, record_file)``: the recorded settings to detect with (None when no
        record is used), the record's summary for ``--json`` (None when no record was read)
        and the record's path (None when there is none). Why a record is not used, or is used
        though not trusted, is appended to ``notes``.

    Raises:
        MeshmarkError: a record named with ``--record`` that is unreadable, fails its check or
            holds a bad setting.
    """
    from ..core.errors import MeshFormatError
    from ..io.record import check_record, read_record

    named = args.record is not None
    record_file = _record_file(args)
    if record_file is None:
        return None, None, None
    try:
        record = read_record(record_file)
    except MeshFormatError as exc:
        if named:
            raise
        notes.append(f"the record beside the file is not used: {exc}")
        return None, None, record_file
    check = check_record(record, key, args.file)
    info = {
        "file": str(record_file),
        "status": check.status,
        "output_matches": check.output_matches,
        "key_matches": record.get("key_fingerprint") == key.fingerprint,
        "used": False,
        "settings_mismatch": [],
        "carriers": list(record.get("carriers", ["intervals"])),
    }
    usable = check.trusted or (named and check.status in ("verified", "unsigned"))
    if named and not usable:
        raise MeshmarkError(
            f"{record_file}: refusing this record: {check.reason} (detect "
            "without --record uses the default settings)"
        )
    recorded = _record_params(record, record_file, named, notes) if usable else None
    if recorded is not None:
        info["used"] = True
        if not check.trusted:
            notes.append(
                f"the record {record_file} is used because --record names it, though {check.reason}"
            )
    elif check.reason:
        info["warning"] = check.reason
        hint = (
            " (name it with --record to use its settings)"
            if check.status in ("verified", "unsigned")
            else ""
        )
        notes.append(f"the record {record_file} is not used: {check.reason}{hint}")
    return recorded, info, record_file


def _carriers(args, info: dict | None) -> str:
    """``--carriers``, else the marks a used record names (``carriers_of_record``; a record
    of 0.3 or earlier: the intervals alone), else ``"auto"`` (both)."""
    from ..carriers.default import carriers_of_record

    if getattr(args, "carriers", None) is not None:
        return args.carriers
    if info is not None and info["used"]:
        return carriers_of_record(info)
    return "auto"


def _run_detection(
    args,
    scene,
    key: Key,
    recorded: Params | None,
    info: dict | None,
    record_file: Path | None,
    notes: list[str],
) -> SceneDetection:
    """Detect with the flags' settings (the record's, when used, under the flags); when they
    differ from the record's, detect again with the recorded ones (at the tester's alpha) and
    note both in ``info`` and ``notes``. ``scene``: ``parts.load_scene``'s (its objects, if
    several, are tested too)."""
    from ..core.params import Params
    from ..io.record import settings_mismatch
    from ..parts import detect_scene

    # the decision level is the tester's (--alpha, else the default), never the record's
    base = recorded.replace(alpha=Params().alpha) if recorded is not None else None
    params = _params(args, base=base)
    carriers = _carriers(args, info)
    det = detect_scene(scene, key, params, search=args.search, carriers=carriers)
    if recorded is not None:
        mismatch = settings_mismatch(recorded, params)
        info["settings_mismatch"] = mismatch
        if mismatch:
            alt = detect_scene(
                scene,
                key,
                recorded.replace(alpha=params.alpha),
                search=args.search,
                carriers=carriers,
            ).detection
            info["with_recorded_settings"] = alt.to_dict()
            notes.append(
                f"settings differ from the record {record_file} ({'; '.join(mismatch)}); "
                f"with the recorded settings: z = {alt.z:.2f}, "
                f"{'WATERMARKED' if alt.watermarked else 'not detected'}"
            )
    return det


def _print_json(args, key: Key, det: Detection | SceneDetection, info: dict | None) -> None:
    """The verdict as one JSON object: the file, the key's fingerprint, the detection (a
    scene's objects under ``"objects"``) and, when a record was read, its summary under
    ``"record"``."""
    out = {"file": str(args.file), "key_fingerprint": key.fingerprint, **det.to_dict()}
    if info is not None:
        out["record"] = info
    print(json.dumps(out, indent=2))


def _print_text(
    args, key: Key, det: Detection, info: dict | None, record_file: Path | None
) -> None:
    """The verdict for a person: the decision and its numbers, the marks tested (a crop mode's
    local parts named), the frame it was found in, where nothing was found outside a crop mode
    a hint for a cropped copy (``--carriers crop``, ``--record``, ``--search crop``), and
    whether the record's settings were used."""
    verdict = "WATERMARKED" if det.watermarked else "not detected"
    print(
        f"{args.file}: {verdict} (key {key.fingerprint}): z = {det.z:.2f}, "
        f"p <= {det.p_value:.3g} (level {det.alpha:g}), D_w = {det.ratio:.4f} "
        f"vs null {det.null_mean:.4f} +- {det.null_sd:.4f}, {det.n_intervals} intervals"
    )
    tested = getattr(det, "carriers_tested", 1)
    parts = _local_parts(_carriers(args, info))  # a crop mode's parts beside the pair's
    if tested >= 2:
        one = tested - len(parts) == 2
        surfaces = "the surface mark" if one else "both surface marks (plain, whitened)"
        local = "".join(f", the {name} mark" for name in parts)
        print(
            f"  marks tested: the interval mark{local} and {surfaces} (surface z = "
            f"{det.surface_z:.2f}); p from the {_MARK_NAMES.get(det.carrier, det.carrier)} "
            f"mark, corrected for {'both' if tested == 2 else f'all {tested}'}"
        )
    if det.frame.startswith("object "):  # a scene's object (parts.detect_scene)
        print(f"  frame: {det.frame}'s own, p corrected for {det.frames_tested} frames tested")
    elif det.frame != "plain":
        print(
            f"  frame: {det.frame} (axis turned {det.axis_turn_deg:.1f} deg, centre moved "
            f"{det.center_shift:.4f} of the extent), p corrected for "
            f"{det.frames_tested} frames tested"
        )
    if not det.watermarked and not parts:
        search = "" if args.search == "crop" else "; another mark: --search crop (seconds)"
        print(
            "  if the mesh was cropped: a mark embedded with --carriers crop is read with "
            f"--carriers crop (or --record ORIGINAL.mark.json){search}"
        )
    if info is not None and info["used"]:
        print(f"  settings from the record {record_file}")
    elif info is not None:
        print(
            f"  record {record_file} not used ({info['status']}"
            f"{'' if info['output_matches'] else ', describes another file'})"
        )


def _print_objects(objects) -> None:
    """One line per object of a scene: its own z (and whether it carries the mark at the
    corrected level), or why it was not tested."""
    if objects:
        print(f"  objects tested each in its own frame ({len(objects)} in the file):")
    for o in objects:
        state = (
            f"z = {o.z:.2f}{', carries the mark' if o.carries_mark else ''}" if o.tested else o.note
        )
        print(f"    {o.name} ({o.vertices:,} vertices): {state}")


def cmd_detect(args) -> int:
    """Test FILE for the key's mark, with the record's settings when it may be used (see the
    module docstring). Exit status 0, or 1 with ``--exit-code`` when not detected."""
    from ..parts import load_scene

    key = _key(args)
    scene = load_scene(args.file)
    notes: list[str] = []
    recorded, info, record_file = _record_settings(args, key, notes)
    found = _run_detection(args, scene, key, recorded, info, record_file, notes)
    det = found.detection
    for note in notes:
        warnings.warn(note, stacklevel=1)
    if args.json:
        _print_json(args, key, found, info)
    else:
        _print_text(args, key, det, info, record_file)
        _print_objects(found.objects)
    return 0 if det.watermarked or not args.exit_code else 1
