"""What the subcommands share: the key and settings flags read back, the exit status."""

from __future__ import annotations

import os

from ..errors import SecretError

__all__ = ["EXIT_USAGE", "JAX_COMMANDS"]

EXIT_USAGE = 2
#: Subcommands that run JAX, so take the compilation cache flags (``compile_cache``).
JAX_COMMANDS = ("embed", "detect", "demo", "experiment", "scan")


def _params(args, base=None):
    """Params from the flags: ``--preset`` (else ``base``, else the defaults), then overrides."""
    from ..params import Params

    preset = getattr(args, "preset", None)
    if preset is not None:
        base = Params.paper() if preset == "paper" else Params()
    params = base or Params()
    changes = {k: v for k, v in (("t_deg", args.t_deg), ("b", args.b),
                                 ("alpha", getattr(args, "alpha", None)),
                                 ("schedule", getattr(args, "schedule", None)),
                                 ("frame", getattr(args, "frame", None)))
               if v is not None}  # fmt: skip
    return params.replace(**changes) if changes else params


def _key(args):
    from ..keys import Key

    if args.key_file is not None:
        return Key.from_file(args.key_file)
    if args.key_env is not None:
        value = os.environ.get(args.key_env)
        if not value:
            raise SecretError(f"environment variable {args.key_env} is not set or empty")
        return Key.from_secret(value)
    return Key.from_secret(args.key)
