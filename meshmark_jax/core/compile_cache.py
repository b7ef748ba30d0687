"""A persistent compilation cache for the ``meshmark`` command and its scan workers.

Each new process compiles the detector's kernels again (seconds on a small CPU). JAX can
keep compiled programs on disk (``jax_compilation_cache_dir``); the command line turns that
on, so that a second ``meshmark detect`` of a mesh of a similar size (the same size bucket,
``padding``) loads its programs instead of compiling them. Importing the library never turns
it on: a program that wants it calls ``enable``.

Where the cache lives, first match wins:

1. ``--no-jax-cache`` (off) or ``--jax-cache DIR`` on the command line;
2. the environment variable ``MESHMARK_JAX_CACHE``: a folder, or ``0`` / ``off`` / ``no`` /
   ``false`` (any case) to turn it off;
3. ``$XDG_CACHE_HOME/meshmark-jax/jax``, else ``~/.cache/meshmark-jax/jax``.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

#: Environment variable naming the cache folder, or turning the cache off.
ENV = "MESHMARK_JAX_CACHE"
_OFF = frozenset({"0", "off", "no", "false", "none"})


def default_dir() -> Path:
    """``$XDG_CACHE_HOME/meshmark-jax/jax`` (``~/.cache`` when the variable is unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "meshmark-jax" / "jax"


def resolve(flag: str | os.PathLike | None = None, disabled: bool = False) -> Path | None:
    """The cache folder from a flag, then ``MESHMARK_JAX_CACHE``, then ``default_dir()``.

    Returns None when the cache is turned off.
    """
    if disabled:
        return None
    if flag is not None:
        return Path(flag).expanduser()
    env = os.environ.get(ENV)
    if env is not None:
        return None if env.strip().lower() in _OFF or not env.strip() else Path(env).expanduser()
    return default_dir()


def enable(path: str | os.PathLike) -> Path | None:
    """Point JAX's persistent compilation cache at ``path`` and cache every program.

    JAX's defaults skip programs that compile in under a second; the detector's kernels
    compile in a fraction of that each, so both thresholds are lowered to cache them all.
    A folder that cannot be made only costs the speed-up: a warning, and None.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        warnings.warn(
            f"{path}: cannot use as compilation cache ({exc.strerror or exc})",
            RuntimeWarning,
            stacklevel=2,
        )
        return None
    import jax

    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def enable_from_environment() -> Path | None:
    """``enable`` the folder that ``MESHMARK_JAX_CACHE`` names (nothing when it is unset).

    For worker processes started by the command line, which passes its choice on this way.
    """
    if os.environ.get(ENV) is None:
        return None
    path = resolve()
    return enable(path) if path is not None else None
