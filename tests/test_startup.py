"""Start-up: lazy imports, a CLI that answers --help without JAX, the compilation cache."""

import json
import os
import subprocess
import sys
from pathlib import Path

import meshmark_jax as mm
from meshmark_jax.core import compile_cache

ROOT = Path(__file__).resolve().parents[1]
EVALUATION = (
    "scipy.stats",
    "matplotlib",
    "vtk",
    "dask",
    "meshmark_jax.evaluation",
    "meshmark_jax.attacks",
    "meshmark_jax.metrics",
    "meshmark_jax.metrics.proximity",
    "meshmark_jax.detection.scan",
    "meshmark_jax.embedding.optimize",
)


def _python(code: str, env: dict | None = None) -> str:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu", **(env or {})}
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, timeout=300
    )
    assert res.returncode == 0, res.stderr
    return res.stdout.strip().splitlines()[-1]


def test_library_imports_no_evaluation_code_and_the_package_no_jax():
    code = f"""import sys
import meshmark_jax
bare = 'jax' in sys.modules
from meshmark_jax import Key, Params, analyse, detect, detect_many, embed, load_mesh
print(bare, [m for m in {EVALUATION!r} if m in sys.modules], callable(meshmark_jax.detect))
"""
    assert _python(code) == "False [] True"


def test_detection_loads_lapack_without_scipy_linalg_and_scipy_still_works(spot, tmp_path):
    # jaxlib's eigh kernels come from scipy.linalg's Cython modules: the detection path loads
    # only those (lapack_kernels.preload); scipy.linalg proper still imports whole afterwards.
    # An OFF file: its NumPy reader does not import trimesh (which imports scipy.spatial).
    path = tmp_path / "spot.off"
    rows = [f"{x!r} {y!r} {z!r}" for x, y, z in spot.vertices.tolist()]
    rows += [f"3 {a} {b} {c}" for a, b, c in spot.faces.tolist()]
    path.write_text(f"OFF\n{spot.n_vertices} {spot.n_faces} 0\n" + "\n".join(rows) + "\n")
    code = f"""import sys
import numpy as np
import meshmark_jax as mm
z = mm.detect(mm.load_mesh({str(path)!r}), 5).z
assert 'trimesh' not in sys.modules
before = 'scipy.linalg' in sys.modules
import scipy.linalg
w = scipy.linalg.eigh(np.diag([3.0, 1.0, 2.0]), eigvals_only=True)
print(before, np.isfinite(z), w.tolist(), callable(scipy.linalg.solve))
"""
    assert _python(code) == "False True [1.0, 2.0, 3.0] True"


def test_names_stay_functions_after_their_submodules_are_imported():
    import meshmark_jax.detection.detect  # noqa: F401
    import meshmark_jax.embedding.embed  # noqa: F401

    assert callable(mm.detect) and callable(mm.embed)
    assert mm.detect.__module__ == "meshmark_jax.carriers.default"
    assert mm.embed.__module__ == mm.detect_many.__module__ == "meshmark_jax.carriers.default"
    assert mm.attacks.__name__.endswith("attacks")


def test_the_old_import_paths_are_refused_with_their_new_home():
    # 0.2.0's flat paths answered with a warning in 0.3; since 0.4.0 they fail, naming the fix
    code = """import meshmark_jax as mm
out = []
for stmt in ("import meshmark_jax.frame", "from meshmark_jax.score import z_from_p"):
    try:
        exec(stmt)
    except ModuleNotFoundError as exc:
        out.append(str(exc).split(": import ")[1])
try:
    mm.statistics
except AttributeError as exc:
    out.append(str(exc).split(": import ")[1])
print(callable(mm.detect), out)
"""
    assert _python(code) == (
        "True ['meshmark_jax.core.frame', 'meshmark_jax.core.score', "
        "'meshmark_jax.core.statistics']"
    )


def test_help_and_version_do_not_import_jax():
    code = """import sys
from meshmark_jax.cli import main
for argv in (['--version'], ['--help'], ['detect', '--help']):
    try:
        main(argv)
    except SystemExit:
        pass
print('jax' in sys.modules, 'numpy' in sys.modules)
"""
    assert _python(code) == "False False"
    out = subprocess.run(
        [sys.executable, "-m", "meshmark_jax.cli", "--version"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=120,
    )
    assert out.stdout.strip() == f"meshmark {mm.__version__}"


def test_cache_folder_rules(monkeypatch, tmp_path):
    monkeypatch.delenv(compile_cache.ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compile_cache.resolve() == tmp_path / "xdg" / "meshmark-jax" / "jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert compile_cache.resolve() == Path.home() / ".cache" / "meshmark-jax" / "jax"
    for off in ("0", "off", "OFF", "false"):
        monkeypatch.setenv(compile_cache.ENV, off)
        assert compile_cache.resolve() is None
    monkeypatch.setenv(compile_cache.ENV, str(tmp_path / "env"))
    assert compile_cache.resolve() == tmp_path / "env"
    assert compile_cache.resolve(tmp_path / "flag") == tmp_path / "flag"
    assert compile_cache.resolve(tmp_path / "flag", disabled=True) is None


COUNT_COMPILES = """import json, sys, jax
events = {"compiles": 0, "cache_hits": 0}
def on_duration(event, secs, **kw):
    if event == "/jax/core/compile/backend_compile_duration":
        events["compiles"] += 1
def on_event(event, **kw):
    if event == "/jax/compilation_cache/cache_hits":
        events["cache_hits"] += 1
jax.monitoring.register_event_duration_secs_listener(on_duration)
jax.monitoring.register_event_listener(on_event)
from meshmark_jax.cli import main
code = main(sys.argv[1:])
print(json.dumps({**events, "exit": code, "cache": jax.config.jax_compilation_cache_dir}))
"""


def _cli_compiles(argv, env) -> dict:
    code = COUNT_COMPILES.replace("sys.argv[1:]", repr([str(a) for a in argv]))
    return json.loads(_python(code, env))


def test_second_cli_detect_of_a_similar_mesh_compiles_nothing(tmp_path, spot, spot_path):
    from meshmark_jax import attacks

    key = mm.Key.from_secret(3)
    key.save(tmp_path / "k.key")
    smaller = tmp_path / "smaller.obj"  # 5 % fewer vertices: the same size bucket
    mm.save_mesh(attacks.simplify(spot, 0.05), smaller)
    cache = tmp_path / "cache"
    env = {compile_cache.ENV: str(cache)}
    plain = ["--key-file", tmp_path / "k.key"]  # the default search: padded shapes too
    first = _cli_compiles(["detect", spot_path, *plain], env)
    assert first["compiles"] > first["cache_hits"] and first["cache"] == str(cache)
    assert any(cache.iterdir())
    second = _cli_compiles(["detect", smaller, *plain], env)
    assert second["compiles"] == second["cache_hits"] > 0, second  # every program from disk


def test_the_library_alone_never_turns_the_cache_on(spot):
    import jax

    mm.detect(spot, 3)  # this process ran no command line with the cache on (conftest)
    assert jax.config.jax_compilation_cache_dir is None
