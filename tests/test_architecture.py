"""The numerics never import the runtime; every package is installed."""

import ast
import tomllib
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "odfdist"
NUMERICS = ("model", "analysis", "decomposition", "filters", "simulation", "imu")


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            out.add("." * node.level + (node.module or ""))
    return out


def test_numerics_import_nothing_from_the_runtime():
    for package in NUMERICS:
        for path in (SRC / package).rglob("*.py"):
            for module in imported_modules(path):
                assert "runtime" not in module and not module.startswith(("zenoh", "msgpack")), (path, module)


def test_the_ros2_format_opens_no_session():
    """odfdist.ros2 is the format (CDR, keys, frames): it imports neither Zenoh nor the runtime."""
    for module in imported_modules(SRC / "ros2.py"):
        assert "runtime" not in module and not module.startswith(("zenoh", "msgpack")), module


def test_every_package_is_listed_in_pyproject():
    listed = set(tomllib.loads((SRC.parents[1] / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"odfdist." + str(p.parent.relative_to(SRC)).replace("/", ".") if p.parent != SRC else "odfdist"
             for p in SRC.rglob("__init__.py")}
    assert found <= listed
