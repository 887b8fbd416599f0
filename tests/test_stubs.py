"""The typed stubs list exactly what the binding exports."""

import ast
from pathlib import Path

import p3._core

STUB = Path(p3.__file__).with_name("_core.pyi")


def test_stub_names_match_the_binding():
    tree = ast.parse(STUB.read_text())
    stubbed = {n.name for n in tree.body if isinstance(n, (ast.ClassDef, ast.FunctionDef))}
    stubbed |= {t.target.id for t in tree.body if isinstance(t, ast.AnnAssign)}
    stubbed = {n for n in stubbed if not n.startswith("_") or n == "__version__"}
    exported = {n for n in dir(p3._core) if not n.startswith("_") or n == "__version__"}
    assert stubbed == exported


def test_stub_methods_exist():
    tree = ast.parse(STUB.read_text())
    for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
        for item in cls.body:
            if isinstance(item, ast.FunctionDef) and not item.name.startswith("__"):
                assert hasattr(getattr(p3._core, cls.name), item.name), f"{cls.name}.{item.name}"
