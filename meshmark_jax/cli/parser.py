"""The ``meshmark`` argument parser: one function per subcommand."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import __version__
from .attack import cmd_attack
from .commands import cmd_demo, cmd_experiment, cmd_keygen, cmd_keys_add, cmd_scan
from .common import JAX_COMMANDS
from .detect import cmd_detect
from .embed import cmd_embed

__all__ = ["build_parser"]


def _add_key_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--key-file", type=Path, help="key file written by 'meshmark keygen'")
    g.add_argument("--key-env", metavar="VAR", help="environment variable holding the secret")
    g.add_argument("--key", metavar="PASSPHRASE", help="passphrase (visible in shell history)")


def _add_search_arg(p) -> None:
    p.add_argument(
        "--search",
        nargs="?",
        const="crop",
        default="robust",
        choices=("off", "robust", "crop"),
        help="frames tested (p corrected exactly): robust (default) the plain frame "
        "and candidates leaving added geometry out; crop (also plain --search) "
        "adds a search for a cropped mesh's frame (seconds); off the plain frame",
    )


def _add_param_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--preset",
        choices=["default", "paper"],
        default=None,
        help="scheme settings: 'default', or 'paper': exactly the paper's equations "
        "(vertex moments, t=1.4, b=0.6)",
    )
    p.add_argument("--t-deg", type=float, help="interval length t in degrees")
    p.add_argument("--b", type=float, help="tail threshold b in sigmas")
    p.add_argument("--alpha", type=float, help="false-alarm level of the decision")
    p.add_argument(
        "--schedule",
        choices=["v1", "v2"],
        default=None,
        help="key schedule version: v2 (default for new marks) or v1 (marks made "
        "by meshmark 0.1.0; a record beside the file says which)",
    )
    p.add_argument(
        "--frame",
        choices=["similarity", "affine"],
        default=None,
        help="frame of the intervals: similarity (default) or affine "
        "(experimental: survives stretch and shear; a record says which)",
    )
    p.add_argument(
        "--layout",
        choices=["angle", "area"],
        default=None,
        help="where the intervals lie: angle (default) or area (experimental, for "
        "--frame affine: on the area quantile of the polar angle; a record says which)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand; ``args.func(args)`` runs the chosen one."""
    parser = argparse.ArgumentParser(prog="meshmark", description="The ``meshmark`` command.")
    parser.add_argument("--version", action="version", version=f"meshmark {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_keygen(sub)
    _add_embed(sub)
    _add_detect(sub)
    _add_demo(sub)
    _add_experiment(sub)
    _add_scan(sub)
    _add_keys_add(sub)
    _add_attack(sub)
    for name in JAX_COMMANDS:
        _add_cache_args(sub.choices[name])
    return parser


def finish(args: argparse.Namespace) -> argparse.Namespace:
    """What argparse cannot check alone: ``embed``'s output file, given second (``embed IN
    OUT``) or as ``-o OUT``, exactly once (else the subcommand's usage error, status 2)."""
    if args.command == "embed":
        if (args.output is None) == (args.output_flag is None):
            how = "two output files" if args.output is not None else "no output file"
            args.usage_error(f"{how}: give the new file as OUTPUT or as -o OUTPUT, once")
        args.output = args.output if args.output is not None else args.output_flag
    return args


def _add_keygen(sub) -> None:
    p = sub.add_parser("keygen", help="write a new random key file (owner-only permissions)")
    p.add_argument("keyfile", type=Path)
    p.add_argument("--force", action="store_true", help="replace an existing key file")
    p.set_defaults(func=cmd_keygen)


def _add_embed_files(p: argparse.ArgumentParser) -> None:
    """``embed``'s input and its output, given second or as ``-o`` (``finish`` checks that it
    is given once)."""
    p.add_argument("input", type=Path)
    p.add_argument("output", type=Path, nargs="?", help="the new file (or -o OUTPUT)")
    p.add_argument(
        "-o", "--output", dest="output_flag", type=Path, metavar="OUTPUT", help="the new file"
    )


def _add_embed(sub) -> None:
    p = sub.add_parser("embed", help="watermark a mesh file into a new file")
    _add_embed_files(p)
    _add_key_args(p)
    _add_param_args(p)
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.add_argument("--json", action="store_true", help="print a JSON report")
    p.add_argument(
        "--method",
        choices=["rule", "optimized"],
        default="rule",
        help="'rule': the paper's G1/G2; 'optimized': optax against the real "
        "simplifiers under an MRMS budget (docs/optimize.md)",
    )
    p.add_argument(
        "--max-mrms",
        type=float,
        metavar="PERCENT",
        help="--method optimized: distortion budget, MRMS in %% of the "
        "bounding-box diagonal (default 0.01)",
    )
    p.add_argument(
        "--attacks",
        metavar="NAME:LEVEL,...",
        help="--method optimized: the attacks to optimise against, e.g. "
        "'quadric:0.5,vtk:0.5' (names: quadric, vtk, smooth, noise, "
        "quantize, loop, midpoint; default: quadric 0.5 and 0.7, vtk 0.5, "
        "smooth 30, noise 0.3, quantize 8)",
    )
    p.add_argument(
        "--steps", type=int, metavar="N", help="--method optimized: optax steps (default 40)"
    )
    p.add_argument(
        "--robust",
        action="store_true",
        help="no-op kept for old scripts (--method optimized is robust)",
    )
    p.add_argument("--lam", type=float, help=argparse.SUPPRESS)
    p.add_argument(
        "--no-record",
        action="store_true",
        help="do not write the mark record OUTPUT.mark.json (settings, key "
        "fingerprint, hashes, self-check) beside the output",
    )
    p.add_argument(
        "--heatmap",
        type=Path,
        metavar="PNG",
        help="also draw the mesh coloured by how far each vertex moved (needs the 'plots' extra)",
    )
    p.add_argument(
        "--carriers",
        choices=["auto", "intervals", "pair", "pair-0.4", "crop", "crop-0.5", "crop-chain"],
        default=None,
        help="'auto' (the default, except with --preset paper): the interval mark and the "
        "whitened surface mark (which survives re-meshing, re-scanning and stretching) where "
        "the mesh takes the surface mark, else the interval mark alone; 'intervals': the "
        "interval mark alone (0.3's default, and --preset paper's); 'pair': both always; "
        "'pair-0.4': 0.4's pair (the plain surface mark); 'crop' (experimental): a local "
        "mark that survives cropping and the surface mark, no interval mark; 'crop-0.5': "
        "0.5's crop mode (one scale for the whole mesh); 'crop-chain' (experimental): crop's "
        "marks and a smooth mark that survives a crop chained with simplification, its "
        "offsets optimised (minutes a mesh)",
    )
    p.add_argument(
        "--refine",
        action="store_true",
        help="where the surface mark does not take because the mesh's faces are uneven (an "
        "adaptive mesh), split the faces that are large as seen from its centre and mark that: "
        "the same surface with more vertices, written as a new file (the input's own layout, "
        "texture coordinates, normals and colours are not kept)",
    )
    p.add_argument(
        "--whole-scene",
        action="store_true",
        help="mark a multi-object file (glTF nodes, OBJ objects or groups) as one "
        "mesh in one frame, not object by object (the default)",
    )
    p.set_defaults(func=cmd_embed, usage_error=p.error)  # ``finish``'s errors


def _add_detect(sub) -> None:
    p = sub.add_parser("detect", help="test a mesh file for a key's watermark")
    p.add_argument("file", type=Path)
    _add_key_args(p)
    _add_param_args(p)
    p.add_argument("--json", action="store_true", help="print a JSON report")
    p.add_argument(
        "--exit-code", action="store_true", help="exit with status 1 when the mark is not detected"
    )
    _add_search_arg(p)
    p.add_argument(
        "--record",
        type=Path,
        metavar="RECORD",
        help="mark record written by 'meshmark embed': detect with its settings "
        "(never its alpha). Default: FILE.mark.json beside FILE, used only when "
        "its MAC verifies with the key and its hash is FILE's; named here, it is "
        "also used for a changed copy or when unsigned (0.1.0), with a warning, "
        "and refused when it fails the MAC",
    )
    p.add_argument("--no-record", action="store_true", help="ignore a FILE.mark.json beside FILE")
    p.add_argument(
        "--carriers",
        choices=["auto", "intervals", "pair-0.4", "all", "crop", "crop-0.5", "crop-chain"],
        default=None,
        help="'auto': test the interval mark and the surface mark (whitened, plain or both, "
        "as the mesh's shape decides), combined exactly; 'intervals': the interval mark "
        "alone; 'pair-0.4': 0.4's test (the interval mark and the plain surface mark); "
        "'all': the interval mark and both surface marks; 'crop': auto's marks and the crop "
        "mode's local mark; 'crop-0.5': the same for a mark of 0.5's crop mode; 'crop-chain': "
        "crop's and the smooth mark. Default: the marks a used record names (a record of 0.3 "
        "or earlier: the intervals; of 0.4: pair-0.4; of --carriers crop: crop; of 0.5's crop "
        "mode: crop-0.5; of --carriers crop-chain: crop-chain), else auto",
    )
    p.set_defaults(func=cmd_detect)


def _add_demo(sub) -> None:
    p = sub.add_parser("demo", help="embed, attack and detect on the bundled mesh")
    p.set_defaults(func=cmd_demo)


def _add_experiment(sub) -> None:
    p = sub.add_parser("experiment", help="ROC/EER study over many keys and attacks")
    p.add_argument("mesh", type=Path)
    p.add_argument("--keys", type=int, default=1000, help="number of keys (default 1000)")
    p.add_argument(
        "--attacks",
        choices=["paper", "benchmark"],
        default=None,
        help="attacks: 'paper' (simplification 0/15/30/40/50 %%, default) or 'benchmark'",
    )
    p.add_argument(
        "--preset",
        dest="attacks_deprecated",
        choices=["paper", "benchmark"],
        help=argparse.SUPPRESS,
    )  # the old spelling of --attacks
    p.add_argument(
        "--simplifier",
        choices=["quadric", "vtk", "both"],
        default="quadric",
        help="simplification by edge collapse, Schroeder decimation (vtk) or both",
    )
    p.add_argument(
        "--params",
        choices=["default", "paper"],
        default="default",
        help="scheme settings: Params() or Params.paper()",
    )
    p.add_argument("--out", type=Path, help="output folder (default experiment-<mesh>)")
    p.add_argument("--seed", type=int, default=0, help="derives keys and attack seeds")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument(
        "--mrms-every",
        type=int,
        default=50,
        help="measure the embedding MRMS on every N-th key (0: never)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_experiment)


def _add_scan(sub) -> None:
    p = sub.add_parser("scan", help="test every mesh of folder trees for every listed key")
    p.add_argument("paths", nargs="+", type=Path, help="mesh files or folders (walked)")
    p.add_argument(
        "--keys",
        type=Path,
        required=True,
        metavar="KEYFILE",
        help="key list: one key file path, or NAME<TAB>64 hex digits, per line",
    )
    p.add_argument(
        "--out",
        type=Path,
        help="results .csv or .json (JSON lines), written to "
        "OUT.partial and renamed to OUT when the scan is complete (an interrupted "
        "scan leaves OUT.partial); default: CSV on stdout. Exit status 2 when no "
        "file could be scanned",
    )
    p.add_argument("--workers", type=int, default=1, help="local worker processes")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on a Dask distributed scheduler, e.g. tcp://scheduler-host:8786",
    )
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_param_args(p)
    _add_search_arg(p)
    p.add_argument(
        "--carriers",
        choices=["auto", "intervals", "pair-0.4", "all", "crop", "crop-0.5", "crop-chain"],
        default="auto",
        help="'auto' (default): every key's interval mark and surface mark (whitened, plain "
        "or both, as each mesh's shape decides), combined exactly; 'intervals': the interval "
        "mark alone (faster); 'pair-0.4': 0.4's test; 'all': both surface marks always; "
        "'crop': auto's and the crop mode's local mark; 'crop-0.5': with 0.5's local mark; "
        "'crop-chain': crop's and the smooth mark",
    )
    p.set_defaults(func=cmd_scan)


def _add_keys_add(sub) -> None:
    p = sub.add_parser("keys-add", help="append key files to a scan key list (mode 0600)")
    p.add_argument("keylist", type=Path, help="the key list (KEYFILE of 'meshmark scan')")
    p.add_argument("key_files", nargs="+", type=Path, help="key files from 'meshmark keygen'")
    p.add_argument("--name", help="name to report the key under (default: file stem)")
    p.set_defaults(func=cmd_keys_add)


def _add_attack(sub) -> None:
    p = sub.add_parser("attack", help="attack a mesh file into a new file (robustness checks)")
    p.add_argument("input", type=Path, nargs="?")
    p.add_argument("output", type=Path, nargs="?")
    p.add_argument(
        "attacks",
        metavar="NAME:LEVEL,...",
        nargs="?",
        help="attacks in order, e.g. quadric:0.5,noise:0.1 (see --list)",
    )
    p.add_argument("--list", action="store_true", help="name the attacks and their levels")
    p.add_argument("--seed", type=int, default=0, help="seed of the random attacks")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.set_defaults(func=cmd_attack)


def _add_cache_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--jax-cache",
        metavar="DIR",
        help="compilation cache folder (default: $MESHMARK_JAX_CACHE, else "
        "~/.cache/meshmark-jax/jax)",
    )
    g.add_argument("--no-jax-cache", action="store_true", help="compile without the cache")
