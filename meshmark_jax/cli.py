"""The ``meshmark`` command.

    meshmark keygen KEYFILE                       write a random key (mode 0600)
    meshmark embed IN OUT --key-file KEYFILE      watermark IN into a new file OUT
    meshmark detect FILE --key-file KEYFILE       is the mark there? (--json for machines)
    meshmark demo                                 the whole story on the bundled mesh

Secrets come from ``--key-file``, ``--key-env VAR`` (an environment variable) or ``--key``
(a passphrase on the command line, which lands in shell history). They never appear in
output; the key's public fingerprint does. Every error a user can cause is one line on stderr
and exit status 2; nothing is written on error.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

from . import __version__
from .errors import MeshmarkError, OutputExistsError, SecretError

__all__ = ["EXIT_USAGE", "build_parser", "cmd_demo", "cmd_detect", "cmd_embed",
    "cmd_experiment", "cmd_keygen", "cmd_keys_add", "cmd_scan", "main"]  # fmt: skip

EXIT_USAGE = 2
#: Subcommands that run JAX, so take the compilation cache flags (``compile_cache``).
JAX_COMMANDS = ("embed", "detect", "demo", "experiment", "scan")


def _add_key_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--key-file", type=Path, help="key file written by 'meshmark keygen'")
    g.add_argument("--key-env", metavar="VAR", help="environment variable holding the secret")
    g.add_argument("--key", metavar="PASSPHRASE", help="passphrase (visible in shell history)")


def _add_search_arg(p) -> None:
    p.add_argument("--search", nargs="?", const="crop", default="robust",
                   choices=("off", "robust", "crop"),
                   help="frames tested (p corrected exactly): robust (default) the plain frame "
                   "and candidates leaving added geometry out; crop (also plain --search) "
                   "adds a search for a cropped mesh's frame (seconds); off the plain frame")


def _add_param_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", choices=["default", "paper"], default=None,
                   help="scheme settings: 'default', or 'paper': exactly the paper's equations "
                   "(vertex moments, t=1.4, b=0.6)")
    p.add_argument("--t-deg", type=float, help="interval length t in degrees")
    p.add_argument("--b", type=float, help="tail threshold b in sigmas")
    p.add_argument("--alpha", type=float, help="false-alarm level of the decision")


def _params(args, base=None):
    """Params from the flags: ``--preset`` (else ``base``, else the defaults), then overrides."""
    from .params import Params

    preset = getattr(args, "preset", None)
    if preset is not None:
        base = Params.paper() if preset == "paper" else Params()
    params = base or Params()
    changes = {k: v for k, v in (("t_deg", args.t_deg), ("b", args.b),
                                 ("alpha", getattr(args, "alpha", None))) if v is not None}
    return params.replace(**changes) if changes else params


def _key(args):
    from .keys import Key

    if args.key_file is not None:
        return Key.from_file(args.key_file)
    if args.key_env is not None:
        value = os.environ.get(args.key_env)
        if not value:
            raise SecretError(f"environment variable {args.key_env} is not set or empty")
        return Key.from_secret(value)
    return Key.from_secret(args.key)


def cmd_keygen(args) -> int:
    from .keys import Key

    key = Key.random()
    key.save(args.keyfile, force=args.force)
    print(f"wrote key {key.fingerprint} to {args.keyfile} (mode 0600); keep it secret")
    return 0


def _progress_bar(event) -> None:
    """Draw one optimiser check (``optimize.Progress``) as a bar on stderr."""
    width = 24
    done = int(round(width * event.step / max(event.total, 1)))
    worst = min(event.hard_z)
    sys.stderr.write(f"\roptimise [{'#' * done}{'.' * (width - done)}] {event.step:4d}/"
                     f"{event.total}  z {event.hard_z[0]:5.2f}  worst attacked z {worst:5.2f}"
                     f"  MRMS {event.mrms_proxy:.4f} %")  # fmt: skip
    sys.stderr.flush()


def _optimize_options(args) -> dict:
    from .optimize import OptimizeConfig

    if args.lam is not None:
        raise MeshmarkError("--lam is gone: the optimiser now meets a distortion budget; use "
                            "--max-mrms PERCENT (default 0.01)")  # fmt: skip
    if args.robust:
        warnings.warn("--robust is a no-op: --method optimized optimises against the real "
                      "attacks by default", UserWarning, stacklevel=2)  # fmt: skip
    config = OptimizeConfig() if args.max_mrms is None else OptimizeConfig(max_mrms=args.max_mrms)
    return {"config": config, "progress": None if args.json else _progress_bar}


def cmd_embed(args) -> int:
    from .embed import embed, self_check
    from .errors import MarkNotTakenError
    from .io import check_output_path, is_conversion, load_mesh, write_verified
    from .progress import stderr_bar

    src, out = Path(args.input), Path(args.output)
    params, key = _params(args), _key(args)
    check_output_path(out, src, args.force)  # fail before the work, not after
    if is_conversion(src, out):
        print(f"meshmark: note: {src.suffix} -> {out.suffix}: writing a plain "
              f"{out.suffix.lstrip('.').upper()} file (positions and triangles only)",
              file=sys.stderr)
    record_file = None
    if not args.no_record:
        from .record import record_path

        record_file = record_path(out)
        if record_file.exists() and (not args.force or os.path.samefile(record_file, src)):
            raise OutputExistsError(f"{record_file}: the mark record exists (use --force to "
                                    "replace it, or --no-record)")
    if args.heatmap is not None:
        from .heatmap import require_matplotlib

        require_matplotlib()
        if args.heatmap.exists() and not args.force:
            raise OutputExistsError(f"{args.heatmap}: exists (use --force to replace it)")
    mesh = load_mesh(src)
    t0 = time.perf_counter()
    method = getattr(args, "method", "rule")
    bar = None if args.json else stderr_bar()
    options = {"progress": bar}
    if method == "optimized":
        options = _optimize_options(args)
    elif args.robust or args.lam is not None or args.max_mrms is not None:
        raise MeshmarkError("--max-mrms, --robust and --lam apply to --method optimized only")
    marked = embed(mesh, key, params, method=method, check=False, **options)
    if method == "optimized" and options.get("progress") is not None:
        sys.stderr.write("\n")
    seconds = time.perf_counter() - t0
    check = None

    def check_written(written):  # the library's self-check, once, on the file read back
        nonlocal check
        try:
            check = self_check(written, key, params)
        except MarkNotTakenError as exc:
            raise MarkNotTakenError(f"{src}: {exc}; nothing written", exc.detection) from None

    write_verified(marked, out, template=src, original=mesh, force=args.force,
                   accept=check_written)
    from .metrics import distortion_report

    report = distortion_report(mesh, marked, progress=bar)
    distortion = {k: v for k, v in report.items() if k != "mrms"}  # mrms: one of the rms_*
    result = {
        "input": str(src), "output": str(out), "key_fingerprint": key.fingerprint,
        "vertices": mesh.n_vertices, "faces": mesh.n_faces, "embed_seconds": seconds,
        "z": check.z, "p_value": check.p_value, "watermarked": check.watermarked,
        **{f"distortion_{k}": v for k, v in distortion.items()},
    }  # fmt: skip
    if record_file is not None or args.json:
        from . import __version__
        from .record import make_record

        rec = make_record(params=params, key_fingerprint=key.fingerprint, method=method,
                          input_path=src, output_path=out, z=check.z, p_value=check.p_value,
                          n_intervals=check.n_intervals, version=__version__,
                          distortion=distortion)  # fmt: skip
        result["record"] = rec
        if record_file is not None:
            _write_text_new(record_file, json.dumps(rec, indent=2) + "\n")
            result["record_file"] = str(record_file)
    if args.heatmap is not None:
        from .heatmap import displacement_heatmap

        result["heatmap"] = str(displacement_heatmap(mesh, marked, args.heatmap, force=True))
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        estimate = "" if report["exact"] else f" (estimate from {report['vertex_samples']:,} " \
            "sampled vertices)"
        print(f"embedded key {key.fingerprint} into {out} ({mesh.n_vertices} vertices, "
              f"{seconds:.2f} s)")
        print(f"  check: z = {check.z:.2f}, p <= {check.p_value:.2g}, "
              f"MRMS = {report['mrms_pct']:.4f} % of bbox diagonal{estimate}, "
              f"SNR = {report['snr_db']:.1f} dB")
        if record_file is not None:
            print(f"  record: {record_file}")
        if args.heatmap is not None:
            print(f"  heatmap: {args.heatmap}")
    return 0


def _write_text_new(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file beside it (no partial file)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def cmd_detect(args) -> int:
    from .detect import detect
    from .io import load_mesh
    from .record import params_from_dict, read_record, record_path, settings_mismatch

    key = _key(args)
    record_file = Path(args.record) if args.record else None
    if record_file is None and not args.no_record and record_path(args.file).is_file():
        record_file = record_path(args.file)
    record = read_record(record_file) if record_file is not None else None
    recorded = params_from_dict(record["params"]) if record is not None else None
    params = _params(args, base=recorded)
    mesh = load_mesh(args.file)
    det = detect(mesh, key, params, search=args.search)
    info, notes = None, []
    if record is not None:
        mismatch = settings_mismatch(recorded, params)
        info = {"file": str(record_file), "settings_mismatch": mismatch,
                "key_matches": record.get("key_fingerprint") == key.fingerprint}
        if not info["key_matches"]:
            notes.append(f"the record {record_file} is of key {record.get('key_fingerprint')}, "
                         f"not {key.fingerprint}")
        if mismatch:
            alt = detect(mesh, key, recorded.replace(alpha=params.alpha), search=args.search)
            info["with_recorded_settings"] = alt.to_dict()
            notes.append(
                f"settings differ from the record {record_file} ({'; '.join(mismatch)}); "
                f"with the recorded settings: z = {alt.z:.2f}, "
                f"{'WATERMARKED' if alt.watermarked else 'not detected'}"
            )
    for note in notes:
        warnings.warn(note, stacklevel=1)
    if args.json:
        out = {"file": str(args.file), "key_fingerprint": key.fingerprint, **det.to_dict()}
        if info is not None:
            out["record"] = info
        print(json.dumps(out, indent=2))
    else:
        verdict = "WATERMARKED" if det.watermarked else "not detected"
        print(f"{args.file}: {verdict} (key {key.fingerprint}): z = {det.z:.2f}, "
              f"p <= {det.p_value:.3g} (level {det.alpha:g}), D_w = {det.ratio:.4f} "
              f"vs null {det.null_mean:.4f} +- {det.null_sd:.4f}, {det.n_intervals} intervals")
        if det.frame != "plain":
            print(f"  frame: {det.frame} (axis turned {det.axis_turn_deg:.1f} deg, centre moved "
                  f"{det.center_shift:.4f} of the extent), p corrected for "
                  f"{det.frames_tested} frames tested")
        elif not det.watermarked and args.search != "crop":
            print("  not detected in the plain frame or the robust candidates; if the mesh was "
                  "cropped, try --search crop")
        if info is not None:
            print(f"  settings from the record {record_file}")
    return 0 if det.watermarked or not args.exit_code else 1


def cmd_demo(args) -> int:
    import numpy as np

    from . import attacks
    from .detect import detect, detect_many
    from .embed import embed
    from .io import bundled_mesh_path, load_mesh
    from .keys import Key
    from .metrics import distortion_report
    from .params import Params

    params = Params()
    path = bundled_mesh_path()
    mesh = load_mesh(path)
    key = Key.from_secret(b"meshmark-demo-key".ljust(32, b"\0"))
    print(f"bundled mesh: {path.name} (Keenan Crane's 'spot', CC0), "
          f"{mesh.n_vertices} vertices, {mesh.n_faces} faces")
    t0 = time.perf_counter()
    marked = embed(mesh, key, params)
    print(f"embedded key {key.fingerprint} in {time.perf_counter() - t0:.2f} s")
    rep = distortion_report(mesh, marked)
    print(f"distortion: MRMS {rep['mrms_pct']:.4f} % of bbox diagonal, Hausdorff "
          f"{rep['hausdorff_pct']:.4f} %, SNR {rep['snr_db']:.1f} dB")
    rot = attacks.random_rotation_matrix(seed=7)
    moved = attacks.similarity(marked, rotation=rot, scale=2.5, translation=(3.0, -1.0, 0.5))
    attacked = attacks.simplify(moved, 0.2)
    harder = attacks.simplify(moved, 0.4)
    print(f"attack: rotate + scale x2.5 + translate, then 20 % simplification "
          f"-> {attacked.n_vertices} vertices, {attacked.n_faces} faces")
    wrong = [Key.from_secret(1_000_000 + i) for i in range(100)]
    rows = [("original, right key", detect(mesh, key, params)),
            ("watermarked, right key", detect(marked, key, params)),
            ("attacked, right key", detect(attacked, key, params)),
            ("harder (40 %), right key", detect(harder, key, params))]
    batch = detect_many(attacked, wrong, params)
    print()
    print(f"{'case':<30} {'D_w':>7} {'z':>7} {'p <=':>9}  decision")
    for name, det in rows:
        print(f"{name:<30} {det.ratio:7.4f} {det.z:7.2f} {det.p_value:9.2g}  "
              f"{'WATERMARKED' if det.watermarked else 'not detected'}")
    print(f"{'attacked, 100 wrong keys':<30} {np.mean(batch.ratio):7.4f} "
          f"{np.max(batch.z):7.2f} {np.min(batch.p_value):9.2g}  "
          f"{int(np.sum(batch.watermarked))} of 100 called watermarked (z shown: max)")
    from .detect import z_threshold

    attacked_z = rows[2][1].z
    rank = 1 + int(np.sum(batch.z >= attacked_z))
    print()
    print(f"after the attack the right key scores z = {attacked_z:.2f}, rank {rank} of 101 keys; "
          f"the decision at level {params.alpha:g} needs z >= {z_threshold(params.alpha):.2f}.")
    print("spot is small (2,930 vertices, a dozen per interval): 40 % simplification takes the "
          "mark below the decision level; larger meshes keep more of it (benchmarks/RESULTS.md).")
    return 0


def _attack_set(args) -> str:
    """``--attacks``; the old ``experiment --preset`` still works, with a warning (elsewhere
    ``--preset`` names scheme settings)."""
    if args.attacks_deprecated is not None:
        warnings.warn("'meshmark experiment --preset' is deprecated: use --attacks (--preset "
                      "names scheme settings in the other commands)", FutureWarning, stacklevel=1)
        if args.attacks is None:
            return args.attacks_deprecated
    return args.attacks or "paper"


def cmd_experiment(args) -> int:
    from .errors import MissingExtraError
    from .evaluation import run_experiment
    from .evaluation.plots import PLOT_HINT, roc_figure
    from .io import load_mesh
    from .params import Params

    params = Params.paper() if args.params == "paper" else Params()
    mesh = load_mesh(args.mesh)
    out = Path(args.out) if args.out else Path(f"experiment-{Path(args.mesh).stem}")
    result = run_experiment(
        mesh, n_keys=args.keys, attacks=_attack_set(args), params=params, seed=args.seed,
        workers=args.workers, progress=not args.quiet, simplifier=args.simplifier,
        mrms_every=args.mrms_every, mesh_name=Path(args.mesh).stem,
    )  # fmt: skip
    result.config["params_preset"] = args.params
    paths = result.write(out, plot=False)
    print(result.table())
    for line in result.errors[:5]:
        print(f"  failed: {line}")
    try:
        paths["roc"] = roc_figure(result, out / "roc.png")
    except MissingExtraError:  # a plain install: the numbers are all there, the figure is not
        print(f"no ROC figure: it needs matplotlib ({PLOT_HINT})")
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def cmd_scan(args) -> int:
    from .scan import RowWriter, format_for, read_keyfile, scan

    params = _params(args)
    keys = read_keyfile(args.keys)
    fmt = format_for(args.out)
    if args.out is not None and Path(args.out).exists() and not args.force:
        raise MeshmarkError(f"{args.out}: exists (use --force to replace it)")
    stream = open(args.out, "w", encoding="utf-8", newline="") if args.out else sys.stdout
    t0 = time.perf_counter()
    files = errors = marks = 0
    try:
        writer = RowWriter(stream, fmt)
        current = None
        for row in scan(args.paths, keys, params, workers=args.workers,
                        scheduler=args.scheduler, progress=None if args.quiet else sys.stderr,
                        search=args.search):
            writer.write([row])
            if row["file"] != current:
                current, files = row["file"], files + 1
            errors += row["error"] is not None
            marks += bool(row["watermarked"])
    finally:
        if stream is not sys.stdout:
            stream.close()
    seconds = time.perf_counter() - t0
    print(f"scanned {files} files against {len(keys)} keys in {seconds:.1f} s "
          f"({files / max(seconds, 1e-9):.2f} files/s): {marks} marks found, {errors} files "
          f"failed" + (f"; rows in {args.out}" if args.out else ""), file=sys.stderr)
    return 0


def cmd_keys_add(args) -> int:
    from .keys import Key
    from .scan import NamedKey, add_keys

    if args.name and len(args.key_files) != 1:
        raise MeshmarkError("--name needs exactly one key file")
    items = [NamedKey(args.name or Path(f).stem, Key.from_file(f)) for f in args.key_files]
    add_keys(args.keylist, items)
    for item in items:
        print(f"added key {item.name} ({item.key.fingerprint}) to {args.keylist} (mode 0600)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="meshmark", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"meshmark {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("keygen", help="write a new random key file (owner-only permissions)")
    p.add_argument("keyfile", type=Path)
    p.add_argument("--force", action="store_true", help="replace an existing key file")
    p.set_defaults(func=cmd_keygen)

    p = sub.add_parser("embed", help="watermark a mesh file into a new file")
    p.add_argument("input", type=Path)
    p.add_argument("output", type=Path)
    _add_key_args(p)
    _add_param_args(p)
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.add_argument("--json", action="store_true", help="print a JSON report")
    p.add_argument("--method", choices=["rule", "optimized"], default="rule",
                   help="'rule': the paper's G1/G2; 'optimized': optax against the real "
                        "simplifiers under an MRMS budget (docs/optimize.md)")
    p.add_argument("--max-mrms", type=float, metavar="PERCENT",
                   help="--method optimized: distortion budget, MRMS in %% of the "
                        "bounding-box diagonal (default 0.01)")
    p.add_argument("--robust", action="store_true",
                   help="no-op kept for old scripts (--method optimized is robust)")
    p.add_argument("--lam", type=float, help=argparse.SUPPRESS)
    p.add_argument("--no-record", action="store_true",
                   help="do not write the mark record OUTPUT.mark.json (settings, key "
                   "fingerprint, hashes, self-check) beside the output")
    p.add_argument("--heatmap", type=Path, metavar="PNG",
                   help="also draw the mesh coloured by how far each vertex moved (needs the "
                   "'plots' extra)")
    p.set_defaults(func=cmd_embed)

    p = sub.add_parser("detect", help="test a mesh file for a key's watermark")
    p.add_argument("file", type=Path)
    _add_key_args(p)
    _add_param_args(p)
    p.add_argument("--json", action="store_true", help="print a JSON report")
    p.add_argument("--exit-code", action="store_true",
                   help="exit with status 1 when the mark is not detected")
    _add_search_arg(p)
    p.add_argument("--record", type=Path, metavar="RECORD",
                   help="mark record written by 'meshmark embed' (default: FILE.mark.json "
                   "beside FILE, when there is one): detect with its settings")
    p.add_argument("--no-record", action="store_true",
                   help="ignore a FILE.mark.json beside FILE")
    p.set_defaults(func=cmd_detect)

    p = sub.add_parser("demo", help="embed, attack and detect on the bundled mesh")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("experiment", help="ROC/EER study over many keys and attacks")
    p.add_argument("mesh", type=Path)
    p.add_argument("--keys", type=int, default=1000, help="number of keys (default 1000)")
    p.add_argument("--attacks", choices=["paper", "benchmark"], default=None,
                   help="attacks: 'paper' (simplification 0/15/30/40/50 %%, default) or "
                   "'benchmark'")
    p.add_argument("--preset", dest="attacks_deprecated", choices=["paper", "benchmark"],
                   help=argparse.SUPPRESS)  # the old spelling of --attacks
    p.add_argument("--simplifier", choices=["quadric", "vtk", "both"], default="quadric",
                   help="simplification by edge collapse, Schroeder decimation (vtk) or both")
    p.add_argument("--params", choices=["default", "paper"], default="default",
                   help="scheme settings: Params() or Params.paper()")
    p.add_argument("--out", type=Path, help="output folder (default experiment-<mesh>)")
    p.add_argument("--seed", type=int, default=0, help="derives keys and attack seeds")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--mrms-every", type=int, default=50,
                   help="measure the embedding MRMS on every N-th key (0: never)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_experiment)

    p = sub.add_parser("scan", help="test every mesh of folder trees for every listed key")
    p.add_argument("paths", nargs="+", type=Path, help="mesh files or folders (walked)")
    p.add_argument("--keys", type=Path, required=True, metavar="KEYFILE",
                   help="key list: one key file path, or NAME<TAB>64 hex digits, per line")
    p.add_argument("--out", type=Path, help="results .csv or .json (JSON lines); default: "
                   "CSV on stdout")
    p.add_argument("--workers", type=int, default=1, help="local worker processes")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask distributed scheduler, e.g. tcp://scheduler-host:8786")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_param_args(p)
    _add_search_arg(p)
    p.set_defaults(func=cmd_scan)

    p = sub.add_parser("keys-add", help="append key files to a scan key list (mode 0600)")
    p.add_argument("keylist", type=Path, help="the key list (KEYFILE of 'meshmark scan')")
    p.add_argument("key_files", nargs="+", type=Path, help="key files from 'meshmark keygen'")
    p.add_argument("--name", help="name to report the key under (default: file stem)")
    p.set_defaults(func=cmd_keys_add)
    for name in JAX_COMMANDS:
        _add_cache_args(sub.choices[name])
    return parser


def _add_cache_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--jax-cache", metavar="DIR",
                   help="compilation cache folder (default: $MESHMARK_JAX_CACHE, else "
                        "~/.cache/meshmark-jax/jax)")  # fmt: skip
    g.add_argument("--no-jax-cache", action="store_true", help="compile without the cache")


def _use_compile_cache(args) -> None:
    """Turn on JAX's persistent compilation cache for a JAX subcommand (and its workers)."""
    if not hasattr(args, "no_jax_cache"):
        return
    from . import compile_cache

    path = compile_cache.resolve(args.jax_cache, args.no_jax_cache)
    if path is not None:
        path = compile_cache.enable(path)
    os.environ[compile_cache.ENV] = str(path) if path is not None else "off"  # scan workers


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    print(f"meshmark: warning: {' '.join(str(message).split())}", file=sys.stderr)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning
            _use_compile_cache(args)
            return args.func(args)
    except MeshmarkError as exc:
        print(f"meshmark: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"meshmark: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
              file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("meshmark: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
