"""The layers of docs/design.md's architecture table, read off the code: every ``import vsrl.X``
(at module level or inside a function) of a module in layer L names L itself or a layer L may
import. Entry points and the Python API (the modules directly under vsrl/) may import any layer."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "vsrl"

#: layer -> the layers it may import (besides itself); docs/design.md, "Architecture".
ALLOWED = {
    "util": set(),
    "vision": {"util"},
    "sim": {"util", "vision"},
    "control": {"util", "vision"},
    "telemetry": set(),
    "servo": {"util", "vision", "sim", "control", "telemetry"},
    "rl": {"util", "vision", "sim", "control", "servo"},
    "experiments": {"util", "vision", "sim", "control", "telemetry", "servo", "rl"},
    "bench": {"util", "vision", "sim", "control", "telemetry", "servo", "rl", "experiments", "ros"},
    "ros": {"util", "vision", "sim", "control", "telemetry", "servo", "rl"},
}


def _vsrl_imports(path: Path) -> set[str]:
    """The vsrl layers a module imports (first package under vsrl), relative imports resolved."""
    package = path.relative_to(ROOT.parent).with_suffix("").parts[:-1]
    layers = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                names = [".".join([*base, node.module] if node.module else base)]
            else:
                names = [node.module or ""]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] == "vsrl" and len(parts) > 1:
                layers.add(parts[1])
    return layers


MODULES = sorted(p for p in ROOT.rglob("*.py") if p.parent != ROOT)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_point_down_the_layers(path):
    layer = path.relative_to(ROOT).parts[0]
    assert layer in ALLOWED, f"{layer} is not a layer of docs/design.md"
    upward = {name for name in _vsrl_imports(path) - {layer} - ALLOWED[layer]
              if (ROOT / name).is_dir()}
    assert not upward, f"vsrl/{path.relative_to(ROOT)} ({layer}) imports {sorted(upward)}"


def test_every_package_is_a_layer():
    packages = {p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    assert packages == set(ALLOWED)
