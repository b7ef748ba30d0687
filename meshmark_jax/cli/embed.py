"""``meshmark embed``: watermark a mesh file into a new file, with its record and report.

Every path and option is checked before the work. The marked mesh, its record and the
heatmap are then written as one transaction (``io.write.Staging``): staged beside their
destinations, verified, and published together with ``os.link`` (which fails if a name was
taken meanwhile, so two embeds to one output cannot both succeed); an error, Ctrl-C or
SIGTERM before publication leaves nothing behind.

A file of several objects (glTF nodes, OBJ ``o`` objects or ``g`` groups) has each object of
``parts.MIN_OBJECT_VERTICES`` vertices or more marked in its own frame (``parts.embed_scene``);
the report and the record list every object, naming those too small to carry a mark.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

from ..core.errors import MeshmarkError, OutputExistsError
from .common import _key, _params, _parse_attacks
from .embed_summary import print_summary

__all__ = ["cmd_embed"]


def _progress_bar(event) -> None:
    """Draw one optimiser check (``optimize.OptimizeCheck``) as a bar on stderr."""
    width = 24
    done = int(round(width * event.step / max(event.total, 1)))
    worst = min(event.hard_z)
    sys.stderr.write(
        f"\roptimise [{'#' * done}{'.' * (width - done)}] {event.step:4d}/"
        f"{event.total}  z {event.hard_z[0]:5.2f}  worst attacked z {worst:5.2f}"
        f"  MRMS {event.mrms_proxy:.4f} %"
    )
    sys.stderr.flush()


class _KeptCheck:
    """The optimiser's progress callback: draws the bar (unless ``--json``) and keeps the
    check of the iterate it returns (the last one marked ``best``), whose hard z's after
    the real attacks the summary reports."""

    def __init__(self, draw: bool):
        self.draw, self.kept = draw, None

    def __call__(self, event) -> None:
        if event.best:
            self.kept = event
        if self.draw:
            _progress_bar(event)

    def attacked(self) -> dict:
        """``{attack: z}`` of the kept iterate on the real attacked meshes."""
        if self.kept is None:
            return {}
        return dict(zip(self.kept.names[1:], self.kept.hard_z[1:], strict=True))


def _optimize_options(args) -> dict:
    from ..embedding.optimize import OptimizeConfig

    if args.lam is not None:
        raise MeshmarkError(
            "--lam is gone: the optimiser now meets a distortion budget; use "
            "--max-mrms PERCENT (default 0.01)"
        )
    if args.robust:
        warnings.warn(
            "--robust is a no-op: --method optimized optimises against the real attacks by default",
            UserWarning,
            stacklevel=2,
        )
    changes = {
        "max_mrms": args.max_mrms,
        "steps": args.steps,
        "attacks": None if args.attacks is None else _parse_attacks(args.attacks),
    }
    config = OptimizeConfig(**{k: v for k, v in changes.items() if v is not None})
    return {"config": config, "progress": _KeptCheck(draw=not args.json)}


#: ``meshmark embed`` reports Metro's exact figures up to this many vertices (a few seconds),
#: the first-order estimate (``metrics.first_order_rms``) beyond.
EMBED_REPORT_EXACT = 100_000
#: Seconds the report may take whatever the embedding took (a spot-sized mesh's exact report
#: takes about 1 s under load; the budget only bites on pathological inputs).
EMBED_REPORT_FLOOR_S = 10.0


class _Terminated(BaseException):
    """SIGTERM, raised in the main thread so that the transaction is rolled back."""


@contextlib.contextmanager
def _sigterm_raises():
    """While embedding, SIGTERM raises ``_Terminated`` (not an instant exit that would leave
    staged files); the previous handler is restored after. Only the main thread can."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminated(signum, frame):
        raise _Terminated

    previous = signal.signal(signal.SIGTERM, terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def cmd_embed(args) -> int:
    try:
        with _sigterm_raises():
            return _embed(args)
    except _Terminated:
        print("meshmark: terminated", file=sys.stderr)
        return 128 + signal.SIGTERM


def _embed(args) -> int:
    from ..core.progress import stderr_bar
    from ..io.record import sign_record
    from ..io.write import Staging
    from ..metrics.report import distortion_report
    from ..parts import load_scene

    src, out = Path(args.input), Path(args.output)
    params, key = _params(args), _key(args)
    method = getattr(args, "method", "rule")
    bar = None if args.json else stderr_bar()
    options = _embed_options(args, method, bar)
    with Staging() as staging:  # leaving it before publish() removes everything staged
        record_file = _check_outputs(args, src, out, staging)  # fail before the work
        mesh = (scene := load_scene(src)).mesh
        t0 = time.perf_counter()
        marked, objects, carried = _mark(scene, key, params, method, options, args)
        kept = options.get("progress") if method == "optimized" else None
        if kept is not None and kept.draw:
            sys.stderr.write("\n")
        seconds = time.perf_counter() - t0
        check, objects = _stage_checked(staging, args, scene, marked, objects, key, params, carried)
        # the summary's figures: Metro's exact report up to 100,000 vertices, beyond it the
        # first-order estimate, and never longer than the embedding took (or than
        # EMBED_REPORT_FLOOR_S, so a small mesh keeps its exact figures on a busy machine):
        # a report cut short falls back to the first-order estimate or a measured subset, and
        # says which
        report = distortion_report(
            mesh,
            marked,
            progress=bar,
            max_seconds=max(seconds, EMBED_REPORT_FLOOR_S),
            first_order_above=EMBED_REPORT_EXACT,
        )
        # mrms: one of the rms_*; the SNR needs the input's vertices (None after --refine)
        distortion = {k: _finite_or_none(v) for k, v in report.items() if k != "mrms"}
        result = {
            "input": str(src),
            "output": str(out),
            "key_fingerprint": key.fingerprint,
            "vertices": mesh.n_vertices,
            "faces": mesh.n_faces,
            "embed_seconds": seconds,
            "z": check.z,
            "p_value": check.p_value,
            "watermarked": check.watermarked,
            "carriers": list(carried),
            **(
                {"refined_vertices": marked.n_vertices}
                if marked.n_vertices != mesh.n_vertices
                else {}
            ),
            **{f"distortion_{k}": v for k, v in distortion.items()},
            **({"objects": [o.to_dict() for o in objects]} if objects else {}),
        }
        if kept is not None:
            result["attacked_z"] = kept.attacked()
        if record_file is not None or args.json:
            rec = sign_record(
                _make_record(
                    result, staging.staged(out), params, key, method, check, distortion, carried
                ),
                key,
            )
            result["record"] = rec
            if record_file is not None:
                staging.write_bytes(record_file, (json.dumps(rec, indent=2) + "\n").encode())
                result["record_file"] = str(record_file)
        if args.heatmap is not None:
            from ..metrics.heatmap import displacement_heatmap

            displacement_heatmap(mesh, marked, staging.path(args.heatmap), force=True)
            result["heatmap"] = str(args.heatmap)
        staging.publish(force=args.force)  # the mesh, its record, the heatmap: all or none
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_summary(args, key, mesh, out, seconds, check, report, record_file, result, params)
    return 0


def _finite_or_none(value):
    """``value``, or None for a float NaN (a figure the run could not measure: JSON has no NaN)."""
    return None if isinstance(value, float) and value != value else value


def _check_outputs(args, src: Path, out: Path, staging) -> Path | None:
    """Check every path before the work: refuse outputs that exist (without ``--force``), a
    heatmap path that is another file of the run or that matplotlib cannot write, folders
    that are missing or not writable (``staging.prepare``). Returns the record's path, or
    None with ``--no-record``."""
    from ..io import check_output_path, is_conversion
    from ..io.record import record_path

    check_output_path(out, src, args.force)
    if getattr(args, "refine", False) and args.heatmap is not None:
        raise MeshmarkError("--heatmap colours the input's vertices: not with --refine")
    record_file = None
    if not args.no_record:
        record_file = record_path(out)
        if record_file.exists() and (not args.force or os.path.samefile(record_file, src)):
            raise OutputExistsError(
                f"{record_file}: the mark record exists (use --force to replace it, or --no-record)"
            )
    if args.heatmap is not None:
        _check_heatmap(args, src, out, record_file)
    staging.prepare([out] + ([args.heatmap] if args.heatmap is not None else []))
    if is_conversion(src, out):
        print(
            f"meshmark: note: {src.suffix} -> {out.suffix}: writing a plain "
            f"{out.suffix.lstrip('.').upper()} file (positions and triangles only)",
            file=sys.stderr,
        )
    stale = record_path(out)
    if args.no_record and args.force and out.exists() and stale.exists():
        warnings.warn(
            f"{stale} describes the file this embed replaces; it is left as it is, "
            "and detect will report it and not use it",
            UserWarning,
            stacklevel=2,
        )
    return record_file


def _same_file(a: Path, b: Path) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    return a.exists() and b.exists() and os.path.samefile(a, b)


def _check_heatmap(args, src: Path, out: Path, record_file: Path | None) -> None:
    """``--heatmap``: its own new file, in an existing folder, of a format matplotlib writes."""
    from ..metrics.heatmap import require_matplotlib

    heatmap = args.heatmap
    others = {
        "the output": out,
        "the input": src,
        "the mark record": record_file,
        "the key file": getattr(args, "key_file", None),
    }
    for what, other in others.items():
        if other is not None and _same_file(heatmap, Path(other)):
            raise MeshmarkError(
                f"--heatmap {heatmap}: that is {what}; give the image a name "
                f"of its own (e.g. {out.with_suffix('.png')})"
            )
    if heatmap.is_dir():
        raise MeshmarkError(f"--heatmap {heatmap}: is a folder; name the image file")
    if not heatmap.parent.is_dir():
        raise MeshmarkError(f"--heatmap {heatmap}: folder {heatmap.parent} does not exist")
    require_matplotlib()
    from matplotlib.backend_bases import FigureCanvasBase

    kinds = FigureCanvasBase.get_supported_filetypes()
    if heatmap.suffix.lower().lstrip(".") not in kinds:
        raise MeshmarkError(
            f"--heatmap {heatmap}: not an image name matplotlib writes (it "
            f"writes {', '.join('.' + k for k in sorted(kinds))})"
        )
    if heatmap.exists() and not args.force:
        raise OutputExistsError(f"--heatmap {heatmap}: exists (use --force to replace it)")


def _embed_options(args, method: str, bar) -> dict:
    """``embed``'s keyword options for ``method``; optimiser flags only with ``optimized``."""
    if method == "optimized":
        return _optimize_options(args)
    if (
        args.robust
        or args.lam is not None
        or args.max_mrms is not None
        or (args.attacks is not None or args.steps is not None)
    ):
        raise MeshmarkError(
            "--max-mrms, --attacks, --steps, --robust and --lam apply to --method optimized only"
        )
    return {"progress": bar}


#: The marks each ``--carriers`` choice writes where they all take (a scene's record where no
#: object took the mark: its self-check then reports that).
NOMINAL_CARRIERS = {
    "intervals": ("intervals",),
    "pair-0.4": ("intervals", "surface"),
    "crop": ("local-rho", "surface-affine"),
    "crop-0.5": ("local", "surface-affine"),
    "crop-chain": ("local-rho", "smooth", "surface-affine"),
}


def _mark(scene, key, params, method: str, options: dict, args):
    """``(marked mesh, ObjectResult per object, carriers)``: a file of several objects has
    each marked in its own frame (``parts.embed_scene``), unless ``--whole-scene``; () for
    one object. ``carriers``: the marks written (``carriers.default.embed_report``; for a
    scene, the pair ``--carriers`` names, as any object may carry it: an object the
    whitening refused carries the plain surface mark, which the whitened pair's detector
    also tests there)."""
    from ..carriers.default import embed_report
    from ..parts import embed_scene

    choice = getattr(args, "carriers", None)
    if choice is None:  # the paper's preset is the paper's interval mark alone
        choice = "intervals" if getattr(args, "preset", None) == "paper" else "auto"
    refine = getattr(args, "refine", False)
    if not scene.parts or getattr(args, "whole_scene", False):
        chosen = embed_report(
            scene.mesh,
            key,
            params,
            method=method,
            carriers=choice,
            check=False,
            refine=refine,
            **options,
        )
        return chosen.mesh, (), chosen.carriers
    if refine:
        raise MeshmarkError(
            f"--refine marks one mesh: {args.input} holds {len(scene.parts)} objects "
            "(add --whole-scene to mark it as one)"
        )
    found = embed_scene(scene, key, params, method=method, carriers=choice, check=False, **options)
    # the marks the objects got (a crop mode's object may fall back to the interval mark or go
    # without the smooth mark); where none took, the mode's own, so the self-check says so
    carried = found.carriers or NOMINAL_CARRIERS.get(choice, ("intervals", "surface-affine"))
    if found.as_one:
        print(
            f"meshmark: note: none of the {len(found.objects)} objects can carry the mark "
            "alone (" + "; ".join(f"{o.name}: {o.note}" for o in found.objects) + "); the "
            "file is marked as one mesh",
            file=sys.stderr,
        )
        return found.mesh, (), carried
    return found.mesh, found.objects, carried


def _stage_checked(staging, args, scene, marked, objects, key, params, carried):
    """Stage ``marked`` as the output, self-checking the file read back (each object's, with
    ``objects``: ``parts.check_scene``) for the marks ``carried``; returns ``(check, objects
    re-tested)``."""
    from ..carriers.default import carriers_of_record, self_check
    from ..core.errors import MarkNotTakenError
    from ..io.write import stage_verified
    from ..parts import check_scene

    src, out, mesh, check = Path(args.input), Path(args.output), scene.mesh, None

    def check_written(written):  # the library's self-check, once, on the file read back
        nonlocal check, objects
        try:
            if objects:
                both = carriers_of_record({"carriers": carried})
                check, objects = check_scene(
                    written, scene.parts, objects, key, params, carriers=both
                )
            else:
                check = self_check(written, key, params, carriers=carried)
        except MarkNotTakenError as exc:
            raise MarkNotTakenError(f"{src}: {exc}; nothing written", exc.detection) from None

    # a refined mesh has other vertices and faces than the input: written as a new file
    template = src if marked.n_vertices == mesh.n_vertices else None
    stage_verified(
        staging,
        marked,
        out,
        template=template,
        original=mesh,
        force=args.force,
        accept=check_written,
    )
    return check, objects


def _make_record(
    result: dict, staged_output: Path, params, key, method: str, check, distortion: dict, carried
) -> dict:
    """The mark record (unsigned) of this embedding; the output hashed from its staged copy."""
    from .. import __version__
    from ..io.record import make_record

    return make_record(
        params=params,
        key_fingerprint=key.fingerprint,
        method=method,
        input_path=result["input"],
        output_path=result["output"],
        z=check.z,
        p_value=check.p_value,
        n_intervals=check.n_intervals,
        version=__version__,
        distortion=distortion,
        output_file=staged_output,
        objects=result.get("objects"),
        carriers=carried,
    )
