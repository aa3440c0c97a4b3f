"""Conventions of the library that a test can hold (docs/conventions.md)."""

import ast
from pathlib import Path

LIBRARY = Path(__file__).resolve().parents[1] / "measurement"


def test_dataclasses_with_arrays_do_not_claim_equality() -> None:
    """== on two values holding numpy arrays has no single answer (it raises); such
    dataclasses compare by identity (eq=False)."""
    claiming = []
    for path in LIBRARY.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ClassDef):
                continue
            decorators = [
                ast.unparse(d) for d in node.decorator_list if "dataclass" in ast.unparse(d)
            ]
            arrays = any(
                isinstance(s, ast.AnnAssign) and "ndarray" in ast.unparse(s.annotation)
                for s in node.body
            )
            if decorators and arrays and "eq=False" not in decorators[0]:
                claiming.append(f"{path.relative_to(LIBRARY.parent)}:{node.lineno} {node.name}")
    assert claiming == [], claiming
