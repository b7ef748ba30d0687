"""``meshmark embed``: watermark a mesh file into a new file, with its record and report."""

from __future__ import annotations

import json
import os
import sys
import time
import warnings
from pathlib import Path

from ..errors import MeshmarkError, OutputExistsError
from .common import _key, _params

__all__ = ["cmd_embed"]


def _progress_bar(event) -> None:
    """Draw one optimiser check (``optimize.Progress``) as a bar on stderr."""
    width = 24
    done = int(round(width * event.step / max(event.total, 1)))
    worst = min(event.hard_z)
    sys.stderr.write(f"\roptimise [{'#' * done}{'.' * (width - done)}] {event.step:4d}/"
                     f"{event.total}  z {event.hard_z[0]:5.2f}  worst attacked z {worst:5.2f}"
                     f"  MRMS {event.mrms_proxy:.4f} %")  # fmt: skip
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
    from ..optimize import OptimizeConfig

    if args.lam is not None:
        raise MeshmarkError("--lam is gone: the optimiser now meets a distortion budget; use "
                            "--max-mrms PERCENT (default 0.01)")  # fmt: skip
    if args.robust:
        warnings.warn("--robust is a no-op: --method optimized optimises against the real "
                      "attacks by default", UserWarning, stacklevel=2)  # fmt: skip
    changes = {"max_mrms": args.max_mrms, "steps": args.steps,
               "attacks": None if args.attacks is None else _parse_attacks(args.attacks)}
    config = OptimizeConfig(**{k: v for k, v in changes.items() if v is not None})
    return {"config": config, "progress": _KeptCheck(draw=not args.json)}


def _parse_attacks(text: str) -> tuple:
    """``"quadric:0.5,vtk:0.5"`` -> ``(("quadric", 0.5), ("vtk", 0.5))`` (checked by
    ``OptimizeConfig``)."""
    out = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, _, level = item.partition(":")
        try:
            out.append((name.strip(), float(level)))
        except ValueError:
            raise MeshmarkError(f"--attacks: {item!r} is not NAME:LEVEL (e.g. quadric:0.5)"
                                ) from None  # fmt: skip
    if not out:
        raise MeshmarkError("--attacks: give at least one NAME:LEVEL (e.g. quadric:0.5)")
    return tuple(out)


#: ``meshmark embed`` reports Metro's exact figures up to this many vertices (a few seconds),
#: the first-order estimate (``metrics.first_order_rms``) beyond.
EMBED_REPORT_EXACT = 100_000


def cmd_embed(args) -> int:
    from ..embed import embed
    from ..io import load_mesh
    from ..metrics import distortion_report
    from ..progress import stderr_bar

    src, out = Path(args.input), Path(args.output)
    params, key = _params(args), _key(args)
    record_file = _check_outputs(args, src, out)  # fail before the work, not after
    mesh = load_mesh(src)
    t0 = time.perf_counter()
    method = getattr(args, "method", "rule")
    bar = None if args.json else stderr_bar()
    options = _embed_options(args, method, bar)
    marked = embed(mesh, key, params, method=method, check=False, **options)
    kept = options.get("progress") if method == "optimized" else None
    if kept is not None and kept.draw:
        sys.stderr.write("\n")
    seconds = time.perf_counter() - t0
    check = _write_checked(args, mesh, marked, key, params, src, out)
    # the summary's figures: Metro's exact report up to 100,000 vertices, beyond it the
    # first-order estimate, so the report never costs more than the embedding
    report = distortion_report(mesh, marked, progress=bar, first_order_above=EMBED_REPORT_EXACT)
    distortion = {k: v for k, v in report.items() if k != "mrms"}  # mrms: one of the rms_*
    result = {
        "input": str(src), "output": str(out), "key_fingerprint": key.fingerprint,
        "vertices": mesh.n_vertices, "faces": mesh.n_faces, "embed_seconds": seconds,
        "z": check.z, "p_value": check.p_value, "watermarked": check.watermarked,
        **{f"distortion_{k}": v for k, v in distortion.items()},
    }  # fmt: skip
    if kept is not None:
        result["attacked_z"] = kept.attacked()
    if record_file is not None or args.json:
        _add_record(result, record_file, params, key, method, check, distortion)
    if args.heatmap is not None:
        from ..heatmap import displacement_heatmap

        result["heatmap"] = str(displacement_heatmap(mesh, marked, args.heatmap, force=True))
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        _print_summary(args, key, mesh, out, seconds, check, report, record_file, result,
                       params)  # fmt: skip
    return 0


def _check_outputs(args, src: Path, out: Path) -> Path | None:
    """Refuse outputs that exist (without ``--force``); returns the record's path, or None."""
    from ..io import check_output_path, is_conversion

    check_output_path(out, src, args.force)
    if is_conversion(src, out):
        print(f"meshmark: note: {src.suffix} -> {out.suffix}: writing a plain "
              f"{out.suffix.lstrip('.').upper()} file (positions and triangles only)",
              file=sys.stderr)
    record_file = None
    if not args.no_record:
        from ..record import record_path

        record_file = record_path(out)
        if record_file.exists() and (not args.force or os.path.samefile(record_file, src)):
            raise OutputExistsError(f"{record_file}: the mark record exists (use --force to "
                                    "replace it, or --no-record)")
    if args.heatmap is not None:
        from ..heatmap import require_matplotlib

        require_matplotlib()
        if args.heatmap.exists() and not args.force:
            raise OutputExistsError(f"{args.heatmap}: exists (use --force to replace it)")
    return record_file


def _embed_options(args, method: str, bar) -> dict:
    """``embed``'s keyword options for ``method``; optimiser flags only with ``optimized``."""
    if method == "optimized":
        return _optimize_options(args)
    if args.robust or args.lam is not None or args.max_mrms is not None or (
        args.attacks is not None or args.steps is not None
    ):
        raise MeshmarkError("--max-mrms, --attacks, --steps, --robust and --lam apply to "
                            "--method optimized only")  # fmt: skip
    return {"progress": bar}


def _write_checked(args, mesh, marked, key, params, src: Path, out: Path):
    """Write ``marked`` to ``out``, self-checking the file read back; returns the check."""
    from ..embed import self_check
    from ..errors import MarkNotTakenError
    from ..io import write_verified

    check = None

    def check_written(written):  # the library's self-check, once, on the file read back
        nonlocal check
        try:
            check = self_check(written, key, params)
        except MarkNotTakenError as exc:
            raise MarkNotTakenError(f"{src}: {exc}; nothing written", exc.detection) from None

    write_verified(marked, out, template=src, original=mesh, force=args.force,
                   accept=check_written)  # fmt: skip
    return check


def _add_record(result: dict, record_file: Path | None, params, key, method: str, check,
                distortion: dict) -> None:  # fmt: skip
    """Put the mark record in ``result`` and write it beside the output when asked to."""
    from .. import __version__
    from ..record import make_record

    rec = make_record(params=params, key_fingerprint=key.fingerprint, method=method,
                      input_path=result["input"], output_path=result["output"], z=check.z,
                      p_value=check.p_value, n_intervals=check.n_intervals,
                      version=__version__, distortion=distortion)  # fmt: skip
    result["record"] = rec
    if record_file is not None:
        _write_text_new(record_file, json.dumps(rec, indent=2) + "\n")
        result["record_file"] = str(record_file)


def _print_summary(args, key, mesh, out: Path, seconds: float, check, report: dict,
                   record_file: Path | None, result: dict, params) -> None:  # fmt: skip
    estimate = {"metro": "", "first-order": " (first-order estimate from the displacements)",
                "metro-sampled": f" (estimate from {report['vertex_samples']:,} sampled "
                                 "vertices)"}[report["method"]]  # fmt: skip
    print(f"embedded key {key.fingerprint} into {out} ({mesh.n_vertices} vertices, "
          f"{seconds:.2f} s)")
    print(f"  check: z = {check.z:.2f}, p <= {check.p_value:.2g}, "
          f"MRMS = {report['mrms_pct']:.4f} % of bbox diagonal{estimate}, "
          f"SNR = {report['snr_db']:.1f} dB")
    if "attacked_z" in result:
        _print_attacked(result["attacked_z"], params)
    if record_file is not None:
        print(f"  record: {record_file}")
    if args.heatmap is not None:
        print(f"  heatmap: {args.heatmap}")


def _print_attacked(attacked: dict, params) -> None:
    """The optimiser's z after each real attack, and what to do about the weak ones."""
    from ..score import z_threshold

    if not attacked:
        return
    level = z_threshold(params.alpha)
    print("  z after the real attacks (kept iterate): "
          + ", ".join(f"{name} {z:.2f}" for name, z in attacked.items()))  # fmt: skip
    weak = [name for name, z in attacked.items() if z < level]
    if weak:
        print(f"  note: below the detection level z {level:.2f} (p {params.alpha:g}) after "
              f"{', '.join(weak)}: the mark may not survive them; a larger --max-mrms "
              "makes it stronger (try twice the budget)")  # fmt: skip


def _write_text_new(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file beside it (no partial file)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
