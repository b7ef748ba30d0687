"""The ``meshmark`` command.

    meshmark keygen KEYFILE                       write a random key (mode 0600)
    meshmark embed IN OUT --key-file KEYFILE      watermark IN into a new file OUT
    meshmark detect FILE --key-file KEYFILE       is the mark there? (--json for machines)
    meshmark demo                                 the whole story on the bundled mesh

Secrets come from ``--key-file``, ``--key-env VAR`` (an environment variable) or ``--key``
(a passphrase on the command line, which lands in shell history). They never appear in
output; the key's public fingerprint does. Every error a user can cause is one line on stderr
and exit status 2; nothing is written on error. A reader that goes away (``meshmark detect ...
| head``) ends the command quietly with status 141, as the pipe's signal ends a Unix tool.
"""

from __future__ import annotations

import os
import sys
import warnings

from ..core.errors import MeshmarkError
from .commands import cmd_demo, cmd_experiment, cmd_keygen, cmd_keys_add, cmd_scan
from .common import EXIT_USAGE
from .detect import cmd_detect
from .embed import cmd_embed
from .parser import build_parser, finish

__all__ = [
    "EXIT_USAGE",
    "build_parser",
    "cmd_demo",
    "cmd_detect",
    "cmd_embed",
    "cmd_experiment",
    "cmd_keygen",
    "cmd_keys_add",
    "cmd_scan",
    "main",
]


def _use_compile_cache(args) -> None:
    """Turn on JAX's persistent compilation cache for a JAX subcommand (and its workers), and
    ask XLA for the host's cores as devices before JAX starts (``core.host_devices``: the
    local passes' dispatches run side by side)."""
    if not hasattr(args, "no_jax_cache"):
        return
    from ..core import compile_cache, host_devices

    host_devices.enable()

    path = compile_cache.resolve(args.jax_cache, args.no_jax_cache)
    if path is not None:
        path = compile_cache.enable(path)
    os.environ[compile_cache.ENV] = str(path) if path is not None else "off"  # scan workers


#: Exit status after the reader of stdout went away: 128 + SIGPIPE, as for a Unix tool that
#: the signal ended (Python ignores SIGPIPE, so a write raises BrokenPipeError instead).
EXIT_PIPE = 141


def _discard_stdout() -> None:
    """Point file descriptor 1 at /dev/null: what is still buffered for the closed pipe is
    dropped at exit instead of raising again ("Exception ignored ... BrokenPipeError")."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # no descriptor (a test's stand-in)
        pass


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    print(f"meshmark: warning: {' '.join(str(message).split())}", file=sys.stderr)


def main(argv=None) -> int:
    parser = build_parser()
    args = finish(parser.parse_args(argv))
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning
            _use_compile_cache(args)
            status = args.func(args)
            sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
            return status
    except BrokenPipeError:  # 'meshmark detect ... | head': the reader has all it wanted
        _discard_stdout()
        return EXIT_PIPE
    except MeshmarkError as exc:
        print(f"meshmark: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(
            f"meshmark: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
            file=sys.stderr,
        )
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("meshmark: interrupted", file=sys.stderr)
        return 130
