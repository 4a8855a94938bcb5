"""The layout's laws: no module reaches into another's private names, the CLI has no import circle."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tsmsim", "estimator")


def _modules():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            yield ".".join(parts[:-1] if parts[-1] == "__init__" else parts), path


def _imports(path: Path):
    """``(module, name)`` of every ``from module import name`` in the file (absolute imports only)."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            for alias in node.names:
                yield node.module, alias.name


def _package_of(module: str, path: Path) -> str:
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


@pytest.mark.parametrize("module, path", list(_modules()), ids=[m for m, _ in _modules()])
def test_private_names_stay_inside_their_package(module, path):
    """A private name (``_x``, not ``__x__``) is imported only by modules of the same package folder."""
    paths = dict(_modules())
    for source, name in _imports(path):
        if source.split(".")[0] not in PACKAGES or not name.startswith("_") or name.endswith("__"):
            continue
        source_package = _package_of(source, paths.get(source, Path(source + ".py")))
        assert source_package == _package_of(module, path), f"{module} imports {name} from {source}"


def test_the_cli_modules_import_each_other_without_a_circle():
    graph = {module: {source for source, _ in _imports(path) if source.startswith("tsmsim.cli")} - {module}
             for module, path in _modules() if module.startswith("tsmsim.cli.")}
    done, active = set(), set()

    def visit(node, trail):
        assert node not in active, f"import circle: {' -> '.join(trail + [node])}"
        if node in done:
            return
        active.add(node)
        for nxt in graph.get(node, ()):
            visit(nxt, trail + [node])
        active.discard(node)
        done.add(node)

    for module in graph:
        visit(module, [])


def test_the_library_below_the_cli_never_imports_it():
    for module, path in _modules():
        if not module.startswith("tsmsim.cli"):
            assert not any(s.startswith("tsmsim.cli") for s, _ in _imports(path)), module
