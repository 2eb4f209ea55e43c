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
    """odfdist.ros2 and ros2gnss are the format (CDR, keys, frames): they import neither Zenoh nor the runtime."""
    for name in ("ros2.py", "ros2gnss.py"):
        for module in imported_modules(SRC / name):
            assert "runtime" not in module and not module.startswith(("zenoh", "msgpack")), (name, module)


def test_every_package_is_listed_in_pyproject():
    listed = set(tomllib.loads((SRC.parents[1] / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"odfdist." + str(p.parent.relative_to(SRC)).replace("/", ".") if p.parent != SRC else "odfdist"
             for p in SRC.rglob("__init__.py")}
    assert found <= listed


# the numerics' layers, lowest first: a package imports only from layers below its own
LAYER = {"model": 0, "decomposition": 1, "filters": 2, "analysis": 3, "simulation": 3, "imu": 4}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def resolved_imports(path: Path) -> set[str]:
    """The odfdist modules ``path`` imports (at the top or inside a function), absolute."""
    package = module_name(path).split(".") if path.name == "__init__.py" else module_name(path).split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("odfdist"))
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            target = ".".join(base + ([node.module] if node.module else []))
            if not target.startswith("odfdist"):
                continue
            for alias in node.names:   # ``from . import wire`` imports the module odfdist.runtime.transport.wire
                sub = f"{target}.{alias.name}"
                out.add(sub if (SRC.parent / sub.replace(".", "/")).with_suffix(".py").exists()
                        or (SRC.parent / sub.replace(".", "/") / "__init__.py").exists() else target)
    return out


def test_the_numerics_import_only_downwards():
    for package, rank in LAYER.items():
        for path in (SRC / package).rglob("*.py"):
            for module in resolved_imports(path):
                other = module.split(".")[1] if module.count(".") else ""
                if other in LAYER and other != package:
                    assert LAYER[other] < rank, f"{module_name(path)} imports {module}: an arrow up"


def test_no_module_imports_itself_round_a_cycle():
    """Every import counts, a function's included (a cycle there is as hard to follow)."""
    graph = {module_name(p): resolved_imports(p) for p in SRC.rglob("*.py")}
    parents = lambda m: {".".join(m.split(".")[:i]) for i in range(2, m.count(".") + 1)}  # noqa: E731
    graph = {m: {t for t in targets if t in graph and t != m and t not in parents(m)} for m, targets in graph.items()}
    state: dict[str, int] = {}

    def visit(m: str, trail: list[str]) -> None:
        state[m] = 1
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                raise AssertionError("import cycle: " + " -> ".join(trail[trail.index(t):] + [m, t]))
            if t not in state:
                visit(t, trail + [m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


def string_literals(path: Path):
    """(line, text) of every string constant of ``path`` that is not a docstring."""
    tree = ast.parse(path.read_text())
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and n.body
            and isinstance(n.body[0], ast.Expr) and isinstance(getattr(n.body[0].value, "value", None), str)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            yield node.lineno, node.value


def test_the_numerics_name_parameters_not_flags_and_the_cli_knows_each():
    """A library call's error names its parameter (```lat_deg```); the command line prints the flag in
    its place (cli.flags), so every parameter the numerics quote must have one."""
    import re

    from odfdist.cli.flags import FLAGS

    for package in LAYER:
        for path in (SRC / package).rglob("*.py"):
            for line, text in string_literals(path):
                assert not re.search(r"--[a-z]", text), f"{path.relative_to(SRC)}:{line}: a flag in {text!r}"
                for name in re.findall(r"`([a-z][a-z0-9_]*)`", text):
                    assert name in FLAGS, f"{path.relative_to(SRC)}:{line}: `{name}` has no flag in cli.flags"


def test_the_runtime_is_layered_transport_run_services_launch():
    """runtime/transport (keys, wire, sessions) imports neither the run nor the services; the run's
    description (run/spec, runconfig, events) imports no service; the services never import launch,
    which sits on top of them all."""
    rank = {"transport": 0, "run": 1, "services": 2}
    for path in (SRC / "runtime").rglob("*.py"):
        mine = module_name(path).split(".")
        if len(mine) < 3:
            continue
        top = mine[2]
        for module in resolved_imports(path):
            other = module.split(".")
            if other[:2] != ["odfdist", "runtime"] or len(other) < 3 or other[2] == top:
                continue
            if module == "odfdist.runtime.run.launch":
                assert False, f"{module_name(path)} imports launch"
            if module_name(path) != "odfdist.runtime.run.launch":
                assert rank[other[2]] < rank[top], f"{module_name(path)} imports {module}: an arrow up"



def test_no_runtime_class_over_300_lines_nor_function_over_80(limits=(300, 80)):
    """The runtime in parts that each do one thing (issue 30's bound: a class of at most 300
    lines, a function or method of at most 80, decorators and docstrings included)."""
    class_limit, function_limit = limits
    too_long = []
    for path in (SRC / "runtime").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
            lines = node.end_lineno - first + 1
            if lines > (class_limit if isinstance(node, ast.ClassDef) else function_limit):
                too_long.append(f"{path.relative_to(SRC)}:{node.lineno} {node.name}: {lines} lines")
    assert not too_long, too_long
