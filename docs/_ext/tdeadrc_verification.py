"""Sphinx directive ``tdeadrc-verification``: the test suite's checks, read from the tests.

For every ``tests/test_*.py`` it reads (with :mod:`ast`, without importing it) the module
docstring, which names the block and the reference it is checked against, the outside
libraries the file imports (python-control, scipy, ...) and the number of tests in it, so
the table follows the suite as it changes.
"""

from __future__ import annotations

import ast
from pathlib import Path

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective

#: outside references a test may import, and how the table names them
REFERENCES = {"control": "python-control", "scipy": "scipy", "sympy": "sympy",
              "dask": "Dask", "pymoo": "pymoo", "hypothesis": "hypothesis",
              "pandas": "pandas", "tomllib": "tomllib", "subprocess": "the command line",
              "playwright": "a browser (Playwright)"}


def _imports(tree: ast.Module) -> list[str]:
    found = []
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names = [node.module]
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "importorskip"
              and node.args and isinstance(node.args[0], ast.Constant)):
            names = [str(node.args[0].value)]
        for n in names:
            top = n.split(".")[0]
            if top in REFERENCES and REFERENCES[top] not in found:
                found.append(REFERENCES[top])
    return found


def _count(tree: ast.Module) -> int:
    n = 0
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.name.startswith("test_"):
            n += 1
    return n


def _first_paragraph(doc: str) -> str:
    para = doc.strip().split("\n\n")[0]
    return " ".join(para.split())


def rows(tests: Path) -> list[tuple[str, str, str, int]]:
    out = []
    for path in sorted(tests.glob("test_*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        doc = ast.get_docstring(tree) or ""
        out.append((path.name, _first_paragraph(doc), ", ".join(_imports(tree)), _count(tree)))
    return out


class VerificationDirective(SphinxDirective):
    has_content = False

    def run(self) -> list[nodes.Node]:
        tests = Path(self.env.srcdir).parent / "tests"
        lines = [".. list-table::", "   :header-rows: 1", "   :widths: 18 60 16 6", "",
                 "   * - test file", "     - what it checks, and against what",
                 "     - outside libraries", "     - tests"]
        for name, doc, refs, n in rows(tests):
            self.env.note_dependency(str(tests / name))
            lines += [f"   * - ``{name}``", f"     - {doc or '—'}", f"     - {refs or '—'}",
                      f"     - {n}"]
        container = nodes.container()
        self.state.nested_parse(StringList(lines, source="tests"), 0, container)
        return container.children


def setup(app):
    app.add_directive("tdeadrc-verification", VerificationDirective)
    return {"parallel_read_safe": True, "version": "1"}
