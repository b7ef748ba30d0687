"""What the subcommands share: the key and settings flags read back, the exit status."""

from __future__ import annotations

import os

from ..core.errors import SecretError

__all__ = ["EXIT_USAGE", "JAX_COMMANDS"]

EXIT_USAGE = 2
#: Subcommands that run JAX, so take the compilation cache flags (``compile_cache``).
JAX_COMMANDS = ("embed", "detect", "demo", "experiment", "scan")


def _params(args, base=None):
    """Params from the flags: ``--preset`` (else ``base``, else the defaults), then overrides."""
    from ..core.params import Params

    preset = getattr(args, "preset", None)
    if preset is not None:
        base = Params.paper() if preset == "paper" else Params()
    params = base or Params()
    changes = {
        k: v
        for k, v in (
            ("t_deg", args.t_deg),
            ("b", args.b),
            ("alpha", getattr(args, "alpha", None)),
            ("schedule", getattr(args, "schedule", None)),
            ("frame", getattr(args, "frame", None)),
            ("layout", getattr(args, "layout", None)),
        )
        if v is not None
    }
    return params.replace(**changes) if changes else params


def _key(args):
    from ..core.keys import Key

    if args.key_file is not None:
        return Key.from_file(args.key_file)
    if args.key_env is not None:
        value = os.environ.get(args.key_env)
        if not value:
            raise SecretError(f"environment variable {args.key_env} is not set or empty")
        return Key.from_secret(value)
    if os.path.isfile(args.key):
        # a key file passed where a passphrase goes would mark with the file's name as the
        # secret, and the key file would then not find that mark (the value is not echoed)
        raise SecretError(
            "--key takes a passphrase, and this one names an existing file: pass a key file "
            "with --key-file (a passphrase that is also a file name: --key-env)"
        )
    return Key.from_secret(args.key)


def _parse_attacks(text: str, flag: str = "--attacks", optional_level: bool = False) -> tuple:
    """``"quadric:0.5,vtk:0.5"`` -> ``(("quadric", 0.5), ("vtk", 0.5))``: registry names
    (``attacks.registry``) with their levels (checked by the registry where they run). With
    ``optional_level``, a missing level reads as 0 (``"loop"``: an attack without a level)."""
    from ..core.errors import MeshmarkError

    out = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, _, level = item.partition(":")
        try:
            missing = optional_level and not level.strip()
            out.append((name.strip(), 0.0 if missing else float(level)))
        except ValueError:
            raise MeshmarkError(f"{flag}: {item!r} is not NAME:LEVEL (e.g. quadric:0.5)") from None
    if not out:
        raise MeshmarkError(f"{flag}: give at least one NAME:LEVEL (e.g. quadric:0.5)")
    return tuple(out)
