"""The package's layers, read from its import graph (every import, at module level or inside a
function): no import from a lower layer to a higher one, no circle between modules, and rclpy
(or anything of ``ros/``) imported nowhere below ``ros/``. docs/architecture.md draws the layers."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "ballcup_ros"
#: bottom to top; a module may import from its own layer and the layers before it
LAYERS = ["common", "robot", "sim", "motion", "task", "io", "learning", "imitation", "envs", "scale", "ros"]
#: entry points above every layer: the lazy public API and ``python -m ballcup_ros``
ENTRIES = {"ballcup_ros", "ballcup_ros.__main__"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def resolve(name: str) -> str | None:
    """The package module an imported dotted name refers to (a module or a name in one)."""
    while name.startswith("ballcup_ros"):
        as_file = PACKAGE.parent / (name.replace(".", "/") + ".py")
        as_pkg = PACKAGE.parent / name.replace(".", "/") / "__init__.py"
        if as_file.exists() or as_pkg.exists():
            return name
        name = name.rpartition(".")[0]
    return None


def import_graph() -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """module -> package modules it imports; module -> top-level external packages it imports."""
    graph, external = {}, {}
    for path in sorted(PACKAGE.rglob("*.py")):
        mod = module_name(path)
        is_pkg = path.name == "__init__.py"
        deps, ext = set(), set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    here = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    here = here[:len(here) - (node.level - 1)]
                    base = ".".join(here + ([base] if base else []))
                names = [base] + [f"{base}.{a.name}" for a in node.names]
            for name in names:
                target = resolve(name)
                if target is not None and target != mod:
                    deps.add(target)
                elif not name.startswith("ballcup_ros"):
                    ext.add(name.split(".")[0])
        graph[mod], external[mod] = deps, ext
    # a package's __init__ is implied by importing any of its modules, not a dependency of its own
    for mod in graph:
        graph[mod] = {d for d in graph[mod] if not (mod.startswith(d + ".") and d.count(".") < mod.count("."))}
    return graph, external


def layer_of(mod: str) -> int | None:
    parts = mod.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else None


GRAPH, EXTERNAL = import_graph()


def test_every_module_belongs_to_a_layer():
    stray = [m for m in GRAPH if m not in ENTRIES and layer_of(m) is None]
    assert not stray, f"modules outside the layers {LAYERS}: {stray}"


def test_no_import_goes_up_a_layer():
    upward = [f"{a} -> {b}" for a, deps in GRAPH.items() for b in deps
              if a not in ENTRIES and layer_of(b) is not None and layer_of(b) > layer_of(a)]
    assert not upward, "imports from a lower layer to a higher one:\n" + "\n".join(sorted(upward))


def test_rclpy_and_ros_only_in_the_ros_layer():
    ros = LAYERS.index("ros")
    bad = [m for m in GRAPH if m not in ENTRIES and layer_of(m) < ros
           and ({"rclpy", "rosidl_runtime_py", "rcl_interfaces"} & EXTERNAL[m]
                or any(layer_of(d) == ros for d in GRAPH[m]))]
    assert not bad, f"modules below ros/ that import rclpy or ros/: {bad}"


def _cycles(graph):
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))
    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    inner = {m: {d for d in deps if d not in ENTRIES} for m, deps in GRAPH.items() if m not in ENTRIES}
    assert not _cycles(inner), f"import circles: {_cycles(inner)}"


@pytest.mark.parametrize("bad", [
    {"ballcup_ros.robot.a": {"ballcup_ros.sim.b"}, "ballcup_ros.sim.b": set()},
])
def test_the_checks_catch_an_upward_import(bad):
    assert any(layer_of(b) > layer_of(a) for a, deps in bad.items() for b in deps)


def test_the_circle_check_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
