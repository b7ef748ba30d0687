"""``meshmark embed``'s summary on standard output: what was written, the self-check, the
distortion, the marks carried, a refinement, each object of a scene, the optimiser's z after
the real attacks (``cli.embed`` calls ``print_summary`` once the files are published)."""

from __future__ import annotations

from pathlib import Path


def print_summary(
    args,
    key,
    mesh,
    out: Path,
    seconds: float,
    check,
    report: dict,
    record_file: Path | None,
    result: dict,
    params,
) -> None:
    estimate = {
        "metro": "",
        "first-order": " (first-order estimate from the displacements)",
        "metro-sampled": f" (estimate from {report['vertex_samples']:,} sampled vertices)",
    }[report["method"]]
    print(
        f"embedded key {key.fingerprint} into {out} ({mesh.n_vertices} vertices, {seconds:.2f} s)"
    )
    snr = report["snr_db"]
    print(
        f"  check: z = {check.z:.2f}, p <= {check.p_value:.2g}, "
        f"MRMS = {report['mrms_pct']:.4f} % of bbox diagonal{estimate}"
        + (f", SNR = {snr:.1f} dB" if snr == snr else "")
    )
    if "refined_vertices" in result:
        print(
            f"  refined: {mesh.n_vertices:,} -> {result['refined_vertices']:,} vertices on the "
            "same surface, written as a new file (the input's layout and attributes not kept)"
        )
    if any(c.startswith("local") for c in result["carriers"]):  # a crop mode (crop_embed)
        other = {
            "smooth": "the smooth mark (which survives a crop chained with simplification)",
            "surface-affine": "the whitened surface mark",
            "surface": "the surface mark",
            "intervals": "the interval mark (the surface mark does not take on this mesh)",
        }
        rest = [other[c] for c in result["carriers"] if not c.startswith("local")]
        rest = ["the local mark (which survives cropping)", *sorted(rest, key=len, reverse=True)]
        print(f"  marks: {', '.join(rest[:-1])} and {rest[-1]}")
    elif "surface-affine" in result["carriers"]:
        print(
            "  marks: the interval mark and the whitened surface mark (which survives "
            "re-meshing and stretching)"
        )
    elif len(result["carriers"]) == 2:
        print("  marks: the interval mark and the surface mark (which survives re-meshing)")
    elif getattr(args, "carriers", None) in (None, "auto") and args.preset != "paper":
        print(
            "  marks: the interval mark alone (the surface mark does not take on this mesh: "
            "too few vertices, faces too large for its bumps, or holes; an adaptive mesh takes "
            "it with --refine)"
        )
    if "objects" in result:
        _print_objects(result["objects"])
    if "attacked_z" in result:
        print_attacked(result["attacked_z"], params)
    if record_file is not None:
        print(f"  record: {record_file}")
    if args.heatmap is not None:
        print(f"  heatmap: {args.heatmap}")


def _print_objects(objects: list[dict]) -> None:
    """One line per object of a scene: its own z, or why it carries no mark."""
    marked = sum(o["carries_mark"] for o in objects)
    print(f"  objects: {marked} of {len(objects)} marked, each in its own frame")
    for o in objects:
        state = f"z = {o['z']:.2f}" if o["carries_mark"] else o["note"]
        print(f"    {o['name']} ({o['vertices']:,} vertices): {state}")


def print_attacked(attacked: dict, params) -> None:
    """The optimiser's z after each real attack, and what to do about the weak ones."""
    from ..core.score import z_threshold

    if not attacked:
        return
    level = z_threshold(params.alpha)
    print(
        "  z after the real attacks (kept iterate): "
        + ", ".join(f"{name} {z:.2f}" for name, z in attacked.items())
    )
    weak = [name for name, z in attacked.items() if z < level]
    if weak:
        print(
            f"  note: below the detection level z {level:.2f} (p {params.alpha:g}) after "
            f"{', '.join(weak)}: the mark may not survive them; a larger --max-mrms "
            "makes it stronger (try twice the budget)"
        )
