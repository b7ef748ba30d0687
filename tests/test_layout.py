"""The package's import graph: no circles, and a detection path that stays small.

Built from the source with ``ast`` (every ``import`` in a module, also those inside
functions), so a lazy import cannot hide a circle.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "meshmark_jax"
#: The detection path: everything ``detect`` needs. None of it may reach the studies, the
#: optimiser, the attacks, the distortion metrics or the command line.
DETECTION_PATH = (
    "core.analysis",
    "core.frame",
    "core.operator",
    "core.keys",
    "core.streams",
    "core.padding",
    "core.statistics",
    "core.score",
    "detection.soft",
    "detection.batched",
    "detection.search",
    "detection.detect",
)
FORBIDDEN = ("evaluation", "embedding", "attacks", "metrics", "cli", "detection.scan")
#: The layers, lowest first: a module imports only modules of its own subpackage or of a lower
#: layer (the package root, the lazy facade, and ``_compat`` stand outside).
LAYERS = (
    ("core",),
    ("io", "attacks"),
    ("metrics",),
    ("detection",),
    ("embedding",),
    ("carriers",),
    ("parts",),
    ("evaluation",),
    ("cli",),
)
#: Longest package file and function (lines, docstrings included). A guard against a module
#: that holds two ideas, not a design rule: 400 and 60 until 0.2.0, raised when ``ruff
#: format`` took over the layout (one argument a line in long calls and signatures) rather
#: than keeping 200 ``fmt: skip`` markers or shortening any docstring.
MAX_FILE_LINES = 450
MAX_FUNCTION_LINES = 80


def module_name(path: Path, root: Path = PACKAGE) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def import_graph(root: Path = PACKAGE) -> dict[str, set[str]]:
    """Module -> the package modules it imports (``meshmark_jax.x.y`` names)."""
    files = {module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        is_package = path.name == "__init__.py"
        package = name if is_package else name.rpartition(".")[0]
        out: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    stem = ".".join(base + ([node.module] if node.module else []))
                else:
                    stem = node.module or ""
                # ``from pkg import sub`` imports the submodule ``pkg.sub`` when there is one
                targets = [
                    f"{stem}.{a.name}" if f"{stem}.{a.name}" in files else stem for a in node.names
                ]
            else:
                continue
            for target in targets:
                while target and target not in files:  # ``import a.b.c`` of a package
                    target = target.rpartition(".")[0]
                if target and target != name:
                    out.add(target)
        graph[name] = out
    return graph


def long_files(root: Path = PACKAGE, limit: int = MAX_FILE_LINES) -> dict[str, int]:
    """Package files over ``limit`` lines: relative path -> line count."""
    counts = {
        str(p.relative_to(root)): len(p.read_text().splitlines())
        for p in sorted(root.rglob("*.py"))
    }
    return {name: n for name, n in counts.items() if n > limit}


def long_functions(root: Path = PACKAGE, limit: int = MAX_FUNCTION_LINES) -> dict[str, int]:
    """Functions (also methods and nested ones) over ``limit`` lines: ``file:name`` -> lines."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    out[f"{path.relative_to(root)}:{node.name}"] = n
    return out


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle as a list of modules (first repeated last), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node):
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for nxt in graph.get(todo.pop(), ()):
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def test_import_graph_sees_the_package():
    graph = import_graph()
    detect, score = "meshmark_jax.detection.detect", "meshmark_jax.core.score"
    assert {detect, score, "meshmark_jax.embedding.rule"} <= set(graph)
    assert score in graph[detect]
    assert "meshmark_jax.embedding.rule" in graph["meshmark_jax.embedding.embed"]


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    """Imports of a module from a higher layer or a sibling of its layer (``a -> b``)."""
    rank = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}

    def layer(module: str):
        parts = module.split(".")
        return parts[1] if len(parts) > 1 and parts[1] in rank else None

    bad = []
    for a, targets in graph.items():
        for b in targets:
            la, lb = layer(a), layer(b)
            if la and lb and la != lb and rank[lb] >= rank[la]:
                bad.append(f"{a} -> {b}")
    return sorted(bad)


def test_every_module_sits_in_a_layer():
    files = [p for p in PACKAGE.rglob("*.py") if p.parent != PACKAGE]
    homes = {p.relative_to(PACKAGE).parts[0] for p in files}
    assert homes <= {pkg for layer in LAYERS for pkg in layer} | {"data"}
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert top == ["__init__.py", "_compat.py", "parts.py"]


def test_imports_go_down_the_layers():
    assert layer_violations(import_graph()) == []


def test_layer_check_can_fail():
    graph = {
        "meshmark_jax.core.score": {"meshmark_jax.detection.detect"},
        "meshmark_jax.io.read": {"meshmark_jax.attacks.cut"},
        "meshmark_jax.cli.main": {"meshmark_jax.core.score"},
    }
    assert layer_violations(graph) == [
        "meshmark_jax.core.score -> meshmark_jax.detection.detect",
        "meshmark_jax.io.read -> meshmark_jax.attacks.cut",
    ]


def test_no_import_circles():
    assert find_cycle(import_graph()) is None


@pytest.mark.parametrize("name", DETECTION_PATH)
def test_detection_path_imports_no_studies_optimiser_or_cli(name):
    graph = import_graph()
    below = reachable(graph, f"meshmark_jax.{name}")
    bad = sorted(
        m for m in below if any(f"{m}.".startswith(f"meshmark_jax.{f}.") for f in FORBIDDEN)
    )
    assert not bad, f"{name} reaches {bad}"


def test_checker_finds_a_circle_and_a_forbidden_import(tmp_path):
    """The checks above can fail: a toy package with a lazy circle and a bad import."""
    pkg = tmp_path / "meshmark_jax"
    (pkg / "evaluation").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from .detect import detect\n")
    (pkg / "score.py").write_text("def f():\n    from .detect import g\n")
    (pkg / "detect.py").write_text("from . import score\nfrom .evaluation.roc import eer\n")
    (pkg / "evaluation" / "__init__.py").write_text("")
    (pkg / "evaluation" / "roc.py").write_text("import numpy\n")
    graph = import_graph(pkg)
    assert graph["meshmark_jax.detect"] == {"meshmark_jax.score", "meshmark_jax.evaluation.roc"}
    assert find_cycle(graph) == ["meshmark_jax.detect", "meshmark_jax.score", "meshmark_jax.detect"]
    assert "meshmark_jax.evaluation.roc" in reachable(graph, "meshmark_jax.detect")


def test_no_package_file_over_the_line_limit():
    assert long_files() == {}


def test_no_function_over_the_line_limit():
    assert long_functions() == {}


def test_size_checks_can_fail(tmp_path):
    """The two size checks see a long file and a long function in a toy package."""
    pkg = tmp_path / "meshmark_jax"
    pkg.mkdir()
    (pkg / "short.py").write_text("def f():\n    return 1\n")
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    (pkg / "long.py").write_text("def g():\n" + body + "\n" * (MAX_FILE_LINES - MAX_FUNCTION_LINES))
    assert long_files(pkg) == {"long.py": MAX_FILE_LINES + 1}
    assert long_functions(pkg) == {"long.py:g": MAX_FUNCTION_LINES + 1}
