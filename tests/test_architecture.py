"""The house rules, checked: learners never import the simulator, imports only point down."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import selfsup_grasp

PACKAGE = Path(selfsup_grasp.__file__).parent
SIMULATOR_FREE = ("core", "data", "perception", "policies", "learners", "evaluation")
FLOORS = {
    # floor: the floors it may import (besides itself)
    "core": set(),
    "sim": {"core"},
    "perception": {"core"},
    "data": {"core"},
    "viz": {"core"},
    "policies": {"core", "perception"},
    "evaluation": {"core", "perception", "data", "viz"},
    "learners": {"core", "perception", "data", "viz", "policies", "evaluation"},
    "env": {"core", "sim", "viz"},
    "pipeline": {"core", "sim", "perception", "data", "viz", "policies", "learners", "evaluation", "env"},
    "cli": {"core", "sim", "perception", "data", "viz", "policies", "learners", "evaluation", "env", "pipeline"},
}


def modules() -> dict[str, Path]:
    return {".".join(p.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__"): p
            for p in sorted(PACKAGE.rglob("*.py"))}


def floor(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def imports(path: Path) -> set[str]:
    """Every selfsup_grasp module a file imports, at the top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("selfsup_grasp"):
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("selfsup_grasp")}
    return found


def test_the_simulator_free_floors_import_without_pybullet():
    names = [m for m in modules() if floor(m) in SIMULATOR_FREE]
    code = ("import sys\nsys.modules['pybullet'] = None\nsys.modules['pybullet_data'] = None\n"
            "import importlib\n" + "".join(f"importlib.import_module({m!r})\n" for m in names) +
            "assert 'pybullet' not in {k for k, v in sys.modules.items() if v is not None}\nprint(len(sys.argv))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert len(names) > 20  # the check covers the floors' modules, not an empty list


def test_imports_only_point_down_the_floors():
    wrong = []
    for module, path in modules().items():
        mine = floor(module)
        if mine in (None, "_shipped"):
            continue
        for target in imports(path):
            theirs = floor(target)
            if theirs not in (None, mine) and theirs not in FLOORS[mine]:
                wrong.append(f"{module} -> {target}")
    assert not wrong, "imports that run up or sideways: " + ", ".join(wrong)


def longest_paths(graph: dict[str, set[str]]) -> dict[str, int]:
    """Each node's floor (0: imports nothing of ours); an import cycle fails the test."""
    depth: dict[str, int] = {}

    def floor_of(node: str, stack: tuple[str, ...] = ()) -> int:
        assert node not in stack, "import cycle: " + " -> ".join((*stack, node))
        if node not in depth:
            depth[node] = 1 + max((floor_of(t, (*stack, node)) for t in graph[node]), default=-1)
        return depth[node]

    for node in graph:
        floor_of(node)
    return depth


def test_no_import_cycle_and_at_most_six_floors():
    """Modules import no cycle; the floors (top-level folders and modules, as the layout shows
    them) stack at most six high, each above everything it imports."""
    mods = modules()
    graph = {m: {t for t in imports(p) if t in mods and t != m and not m.startswith(t + ".")} for m, p in mods.items()}
    longest_paths(graph)
    rooms: dict[str, set[str]] = {}
    for module, targets in graph.items():
        room = floor(module)
        if room is not None:
            rooms.setdefault(room, set()).update(floor(t) for t in targets if floor(t) not in (None, room))
    floors = longest_paths(rooms)
    assert max(floors.values()) + 1 <= 6, floors


def test_no_module_over_400_lines():
    long = {m: n for m, p in modules().items() if (n := len(p.read_text().splitlines())) > 400}
    assert not long, f"modules over 400 lines: {long}"


def learner_names() -> list[str]:
    from selfsup_grasp.learners.registry import learners

    return sorted(learners())


def test_only_a_learner_and_the_modules_named_after_it_name_it():
    """Nothing outside `learners/` depends on a learner's code unless its file is named after
    a learner (`pipeline/s4g_labels.py`, `cli/gpd.py`): compare, bench, the robot tests, the
    campaigns and the policy registry reach every learner through the registries."""
    names = learner_names()
    assert names == ["gpd", "pinto_gupta", "s4g"]
    named = {f"{name}_" for name in names} | set(names)
    learner_modules = {m for m in modules() if m.startswith("selfsup_grasp.learners.")
                       and m.split(".")[2] in names}
    wrong = []
    for module, path in modules().items():
        if floor(module) == "learners":
            continue
        stem = path.stem if path.stem != "__init__" else path.parent.name
        if stem in names or any(stem.startswith(prefix) for prefix in named if prefix.endswith("_")):
            continue  # a module named after its learner
        text = path.read_text()
        for target in imports(path):
            parts = target.split(".")
            if target in learner_modules or any(p in names or any(p.startswith(f"{n}_") for n in names)
                                                for p in parts[2:3] if floor(target) not in ("learners",)):
                wrong.append(f"{module} imports {target}")
        for name in names:
            if f"learners.{name}" in text or f"learners/{name}" in text:
                wrong.append(f"{module} names learners.{name}")
    assert not wrong, "modules that name a learner: " + "; ".join(sorted(set(wrong)))
