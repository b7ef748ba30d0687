"""The other subcommands: keygen, demo, experiment, scan, keys-add (embed and detect have
their own modules).

Each takes the parsed ``argparse.Namespace`` and returns the exit status; heavy modules (JAX,
the evaluation code) are imported inside, so ``meshmark --help`` stays fast.
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

from ..core.errors import MeshmarkError
from .common import _params

__all__ = ["cmd_demo", "cmd_experiment", "cmd_keygen", "cmd_keys_add", "cmd_scan"]


def cmd_keygen(args) -> int:
    from ..core.keys import Key

    key = Key.random()
    key.save(args.keyfile, force=args.force)
    print(f"wrote key {key.fingerprint} to {args.keyfile} (mode 0600); keep it secret")
    return 0


def cmd_demo(args) -> int:

    from .. import attacks
    from ..carriers.default import detect, detect_many, embed
    from ..core.keys import Key
    from ..core.params import Params
    from ..io import bundled_mesh_path, load_mesh
    from ..metrics.report import distortion_report

    params = Params()
    path = bundled_mesh_path()
    mesh = load_mesh(path)
    key = Key.from_secret(b"meshmark-demo-key".ljust(32, b"\0"))
    print(
        f"bundled mesh: {path.name} (Keenan Crane's 'spot', CC0), "
        f"{mesh.n_vertices} vertices, {mesh.n_faces} faces"
    )
    t0 = time.perf_counter()
    marked = embed(mesh, key, params)
    print(f"embedded key {key.fingerprint} in {time.perf_counter() - t0:.2f} s")
    rep = distortion_report(mesh, marked)
    print(
        f"distortion: MRMS {rep['mrms_pct']:.4f} % of bbox diagonal, Hausdorff "
        f"{rep['hausdorff_pct']:.4f} %, SNR {rep['snr_db']:.1f} dB"
    )
    rot = attacks.random_rotation_matrix(seed=7)
    moved = attacks.similarity(marked, rotation=rot, scale=2.5, translation=(3.0, -1.0, 0.5))
    attacked = attacks.simplify(moved, 0.2)
    harder = attacks.simplify(moved, 0.4)
    print(
        f"attack: rotate + scale x2.5 + translate, then 20 % simplification "
        f"-> {attacked.n_vertices} vertices, {attacked.n_faces} faces"
    )
    wrong = [Key.from_secret(1_000_000 + i) for i in range(100)]
    rows = [
        ("original, right key", detect(mesh, key, params)),
        ("watermarked, right key", detect(marked, key, params)),
        ("attacked, right key", detect(attacked, key, params)),
        ("harder (40 %), right key", detect(harder, key, params)),
    ]
    _print_demo(rows, detect_many(attacked, wrong, params), params)
    return 0


def _print_demo(rows: list, batch, params) -> None:
    """The demo's table: each case's D_w, z, p and decision, then the wrong keys' row."""
    import numpy as np

    print()
    print(f"{'case':<30} {'D_w':>7} {'z':>7} {'p <=':>9}  decision")
    for name, det in rows:
        print(
            f"{name:<30} {det.ratio:7.4f} {det.z:7.2f} {det.p_value:9.2g}  "
            f"{'WATERMARKED' if det.watermarked else 'not detected'}"
        )
    print(
        f"{'attacked, 100 wrong keys':<30} {np.mean(batch.ratio):7.4f} "
        f"{np.max(batch.z):7.2f} {np.min(batch.p_value):9.2g}  "
        f"{int(np.sum(batch.watermarked))} of 100 called watermarked (z shown: max)"
    )
    from ..detection.detect import z_threshold

    attacked_z = rows[2][1].z
    rank = 1 + int(np.sum(batch.z >= attacked_z))
    print()
    print(
        f"after the attack the right key scores z = {attacked_z:.2f}, rank {rank} of 101 keys; "
        f"the decision at level {params.alpha:g} needs z >= {z_threshold(params.alpha):.2f}."
    )
    print(
        "spot is small (2,930 vertices, a dozen per interval): 40 % simplification takes the "
        "mark below the decision level; larger meshes keep more of it (benchmarks/RESULTS.md)."
    )


def _attack_set(args) -> str:
    """``--attacks``; the old ``experiment --preset`` still works, with a warning (elsewhere
    ``--preset`` names scheme settings)."""
    if args.attacks_deprecated is not None:
        warnings.warn(
            "'meshmark experiment --preset' is deprecated: use --attacks (--preset "
            "names scheme settings in the other commands)",
            FutureWarning,
            stacklevel=1,
        )
        if args.attacks is None:
            return args.attacks_deprecated
    return args.attacks or "paper"


def cmd_experiment(args) -> int:
    from ..core.errors import MissingExtraError
    from ..core.params import Params
    from ..evaluation import run_experiment
    from ..evaluation.plots import PLOT_HINT, roc_figure
    from ..io import load_mesh

    params = Params.paper() if args.params == "paper" else Params()
    mesh = load_mesh(args.mesh)
    out = Path(args.out) if args.out else Path(f"experiment-{Path(args.mesh).stem}")
    result = run_experiment(
        mesh,
        n_keys=args.keys,
        attacks=_attack_set(args),
        params=params,
        seed=args.seed,
        workers=args.workers,
        progress=not args.quiet,
        simplifier=args.simplifier,
        mrms_every=args.mrms_every,
        mesh_name=Path(args.mesh).stem,
    )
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
    """Scan; rows go to ``--out`` through ``OUT.partial``, renamed to OUT once the scan is
    whole (an interrupted or failed scan leaves ``OUT.partial`` and says so). Exit status 2
    when no file was scanned successfully (none found, or every one failed)."""
    import os

    from ..carriers.default import scan
    from ..detection.scan import RowWriter, format_for, read_keyfile

    params = _params(args)
    keys = read_keyfile(args.keys)
    fmt = format_for(args.out)
    out = Path(args.out) if args.out else None
    if out is not None and out.exists() and not args.force:
        raise MeshmarkError(f"{out}: exists (use --force to replace it)")
    partial = out.with_name(out.name + ".partial") if out is not None else None
    stream = open(partial, "w", encoding="utf-8", newline="") if partial else sys.stdout
    t0 = time.perf_counter()
    files = errors = marks = 0
    first_error = None
    try:
        writer = RowWriter(stream, fmt)
        current = None
        for row in scan(
            args.paths,
            keys,
            params,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=None if args.quiet else sys.stderr,
            search=args.search,
            carriers=args.carriers,
        ):
            writer.write([row])
            if row["file"] != current:
                current, files = row["file"], files + 1
            errors += row["error"] is not None
            first_error = first_error or row["error"]
            marks += bool(row["watermarked"])
    except BaseException as exc:
        if partial is not None or not isinstance(exc, BrokenPipeError):  # '| head' is quiet
            where = f"in {partial}" if partial else "above on stdout"
            print(
                f"meshmark: scan stopped after {files} files: the rows {where} are partial",
                file=sys.stderr,
            )
        raise
    finally:
        if stream is not sys.stdout:
            stream.close()
    if partial is not None:
        os.replace(partial, out)
    counts = (files, errors, marks, first_error)
    _scan_outcome(counts, len(keys), time.perf_counter() - t0, out, args.paths, args.scheduler)
    return 0


def _scan_outcome(counts, n_keys: int, seconds: float, out, paths, scheduler) -> None:
    """Say what the scan did on stderr; raise when it found no file or every file failed."""
    files, errors, marks, first_error = counts
    print(
        f"scanned {files} files against {n_keys} keys in {seconds:.1f} s "
        f"({files / max(seconds, 1e-9):.2f} files/s): {marks} marks found, {errors} files "
        f"failed" + (f"; rows in {out}" if out else ""),
        file=sys.stderr,
    )
    if files == 0:
        raise MeshmarkError("no mesh files found in " + ", ".join(map(str, paths)))
    if errors == files:
        hint = "; the workers must see the files at the same paths" if scheduler else ""
        raise MeshmarkError(f"every file failed ({errors} of {files}), e.g. {first_error}{hint}")


def cmd_keys_add(args) -> int:
    from ..core.keys import Key
    from ..detection.scan import NamedKey, add_keys

    if args.name and len(args.key_files) != 1:
        raise MeshmarkError("--name needs exactly one key file")
    items = [NamedKey(args.name or Path(f).stem, Key.from_file(f)) for f in args.key_files]
    add_keys(args.keylist, items)
    for item in items:
        print(f"added key {item.name} ({item.key.fingerprint}) to {args.keylist} (mode 0600)")
    return 0
