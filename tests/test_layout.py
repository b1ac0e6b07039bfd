"""The package layout's import rule: dependencies point one way.

_jit and errors (the one base class of input errors) are leaves every subpackage may
import; output (files, tables, figures) may use them (its figure cache lives beside the
compiled-code cache and is keyed by the package's source digest) and nothing else;
blocks < plants < scenario < sim < deploy < analysis < studies < paper < ui < cli.  A module
may import its own subpackage and the ones below it, never above.  Besides ``__init__.py``,
the only top-level modules are the leaves and ``export.py``, the public name of
``deploy.export``.
"""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "src" / "tdeadrc"
ORDER = ["_jit", "errors", "output", "blocks", "plants", "scenario", "sim", "deploy",
         "analysis", "studies", "paper", "ui", "cli"]
LEAVES = {"_jit", "errors"}
#: top-level modules that only give a subpackage's module its public name
ALIASES = {"export.py"}


def _allowed(sub: str) -> set[str]:
    if sub == "output":
        return LEAVES | {"output"}
    if sub in LEAVES:
        return {sub}
    return set(ORDER[:ORDER.index(sub) + 1])


def _modules():
    return [p for p in PKG.rglob("*.py") if "__pycache__" not in p.parts]


def _imports(path: Path) -> list[tuple[int, str]]:
    """Subpackages of tdeadrc imported by ``path`` (relative and absolute forms)."""
    rel = path.relative_to(PKG).with_suffix("").parts
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(rel[:len(rel) - node.level])
                target = base + (node.module.split(".") if node.module else [])
                if not target:  # "from .. import x": x is a subpackage or __version__
                    target = [a.name for a in node.names][:1]
            elif node.module and node.module.split(".")[0] == "tdeadrc":
                target = node.module.split(".")[1:]
            else:
                continue
            if target and target[0] != "__version__":
                out.append((node.lineno, target[0]))
        elif isinstance(node, ast.Import):
            for a in node.names:
                parts = a.name.split(".")
                if parts[0] == "tdeadrc" and len(parts) > 1:
                    out.append((node.lineno, parts[1]))
    return out


def test_every_module_is_in_a_known_subpackage():
    for path in _modules():
        rel = path.relative_to(PKG)
        if len(rel.parts) == 1:
            assert rel.name in ("__init__.py", "_jit.py", "errors.py") or rel.name in ALIASES, \
                f"{rel}: put it in a subpackage"
        else:
            assert rel.parts[0] in ORDER, rel


def test_imports_point_down():
    bad = []
    for path in _modules():
        rel = path.relative_to(PKG)
        if len(rel.parts) == 1 and (rel.name == "__init__.py" or rel.name in ALIASES):
            continue  # the public API gathers from everywhere
        sub = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        for line, target in _imports(path):
            if target not in _allowed(sub) and target in ORDER:
                bad.append(f"{rel}:{line} imports {target}")
    assert not bad, "\n".join(bad)


def test_only_cli_parses_argv():
    for path in _modules():
        rel = path.relative_to(PKG)
        if rel.parts[0] == "cli":
            continue
        text = path.read_text(encoding="utf-8")
        assert "argparse" not in text and "sys.argv" not in text, rel


def test_no_long_module_without_a_reason():
    for path in _modules():
        lines = path.read_text(encoding="utf-8").splitlines()
        if len(lines) > 550:
            head = "\n".join(lines[:40]).lower()
            assert "long because" in head, f"{path.relative_to(PKG)}: {len(lines)} lines"
