"""measurement/ is a pure library: it imports nothing from the service or web/ORM stacks."""

import ast
from pathlib import Path

FORBIDDEN = {
    "app",
    "fastapi",
    "starlette",
    "sqlalchemy",
    "pydantic",
    "pydantic_settings",
    "alembic",
    "uvicorn",
    "httpx",
    "celery",
}
MEASUREMENT = Path(__file__).resolve().parents[1] / "measurement"


def imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_measurement_imports_no_service_code() -> None:
    files = sorted(MEASUREMENT.rglob("*.py"))
    assert len(files) > 5
    bad = {str(f.relative_to(MEASUREMENT)): sorted(imported_roots(f) & FORBIDDEN) for f in files}
    assert {k: v for k, v in bad.items() if v} == {}
