"""Layering contracts (issue 25), checked statically over every import statement, lazy ones included.

- the runtime imports no torch and nothing from models / engine / export / data / losses / targets:
  a deployment install runs it without them;
- nothing outside ``siamtrack/cli`` imports ``siamtrack.cli``: the apps sit on top, the composition
  root is :mod:`siamtrack.engine.build`;
- models import no engine, data or export: a network is built and run without a trainer or a dataset.

A backend that needs torch registers itself from outside the runtime (see runtime/registry.py).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "siamtrack"

#: package (path under siamtrack/) -> import prefixes its modules may never name
FORBIDDEN = {
    "runtime": ("torch", "torchvision", "siamtrack.models", "siamtrack.engine", "siamtrack.export",
                "siamtrack.data", "siamtrack.losses", "siamtrack.targets", "siamtrack.cli"),
    "models": ("siamtrack.engine", "siamtrack.data", "siamtrack.export", "siamtrack.cli"),
}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(source: str, module: str, is_package: bool = False) -> list[tuple[int, str]]:
    """``(line, absolute module name)`` of every import in ``source``, the text of ``module`` (relative resolved)."""
    here = module.split(".") if is_package else module.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(here[:len(here) - node.level + 1] + ([base] if base else []))
            found += [(node.lineno, f"{base}.{alias.name}" if alias.name != "*" else base) for alias in node.names]
    return found


def file_imports(path: Path) -> list[tuple[int, str]]:
    return imports(path.read_text(), module_name(path), path.name == "__init__.py")


def named(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def violations(files, forbidden) -> list[str]:
    return [f"{path.relative_to(PACKAGE.parent)}:{line} imports {module}"
            for path in files for line, module in file_imports(path)
            if any(named(module, p) for p in forbidden)]


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_stay_below_it(package):
    files = sorted((PACKAGE / package).rglob("*.py"))
    assert files
    assert violations(files, FORBIDDEN[package]) == []


def test_only_the_cli_imports_the_cli():
    files = [p for p in sorted(PACKAGE.rglob("*.py")) if "cli" not in p.relative_to(PACKAGE).parts[:1]]
    assert violations(files, ("siamtrack.cli",)) == []


def test_the_checker_sees_lazy_and_relative_imports():
    source = "def f():\n    import torch\n    from ..export import onnx_export\n    from . import bundle\n"
    assert [m for _, m in imports(source, "siamtrack.runtime.probe")] == [
        "torch", "siamtrack.export.onnx_export", "siamtrack.runtime.bundle"]
    assert [m for _, m in imports("from .siamfc import X", "siamtrack.runtime", is_package=True)] == [
        "siamtrack.runtime.siamfc.X"]
