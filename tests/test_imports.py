"""The package's import graph: no circle among module-level imports, and the learner
(`uav_rl/ppo/`) imports nothing above it (no run directory, CLI, policy loader or command), even
inside a function. Read from the source (no import runs)."""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).parents[1] / "uav_rl"
BELOW_THE_LEARNER = {
    "uav_rl.config",
    "uav_rl.env",
    "uav_rl.task",
    "uav_rl.validation",
    "uav_rl.layout",
    "uav_rl.worlds",
    "uav_rl.physics",
    "uav_rl.sensor",
    "uav_rl.collision",
    "uav_rl.quadrotor",
    "uav_rl.rigid_body",
    "uav_rl.scene",
    "uav_rl.mjx_import",
    "uav_rl.planner",
}


def _name(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _imports(path: pathlib.Path, module_level: bool) -> set[str]:
    """uav_rl modules `path` imports (`from uav_rl.x import y` counts as uav_rl.x.y where that
    is a module, else uav_rl.x); only the module's top-level statements when `module_level`
    (a function's import runs later and cannot close a circle at import time)."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if module_level else list(ast.walk(tree))
    out = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("uav_rl")}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if not node.module.startswith("uav_rl"):
                continue
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in MODULES else node.module)
    return out


def test_no_import_circle():
    graph = {m: _imports(p, module_level=True) & set(MODULES) for m, p in MODULES.items()}
    # a module's own package __init__ runs first anyway: not an edge of a circle
    graph = {m: {d for d in deps if not m.startswith(d + ".")} for m, deps in graph.items()}
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                raise AssertionError("import circle: " + " -> ".join([*path, m, d]))
            if d not in state:
                visit(d, [*path, m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("uav_rl.ppo")))
def test_the_learner_imports_nothing_above_it(module):
    above = {
        d
        for d in _imports(MODULES[module], module_level=False)
        if not d.startswith("uav_rl.ppo") and d not in BELOW_THE_LEARNER
    }
    assert not above, f"{module} imports {sorted(above)}"
