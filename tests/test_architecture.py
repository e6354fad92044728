"""The house rules, checked: learners never import the simulator, imports only point down."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import selfsup_grasp

PACKAGE = Path(selfsup_grasp.__file__).parent
SIMULATOR_FREE = ("core", "data", "perception", "policies", "learning", "evaluation")
BELOW_LEARNERS = {"core", "sim", "perception", "data", "viz", "policies", "evaluation", "env", "learning", "pipeline",
                  "cli"}
FLOORS = {
    # floor: the floors it may import (besides itself)
    "core": set(),
    "sim": {"core"},
    "perception": {"core"},
    "data": {"core"},
    "viz": {"core"},
    "learning": {"core"},
    "policies": {"core", "perception"},
    "evaluation": {"core", "perception", "data", "viz"},
    "env": {"core", "sim", "viz"},
    "pipeline": {"core", "sim", "perception", "data", "viz", "policies", "learning", "evaluation", "env"},
    "cli": {"core", "sim", "perception", "data", "viz", "policies", "learning", "evaluation", "env", "pipeline"},
    "learners": BELOW_LEARNERS,
}
MODEL_SIDE = {"core", "perception", "data", "viz", "policies", "evaluation", "learning"}
"""What a learner's model side (config, data, net, train, policy, plugin, stores, streams) may
import: the simulator-free floors. Its `jobs/` may use the simulator and the pipeline as well,
its `commands.py` the CLI's shared options too."""


def modules() -> dict[str, Path]:
    return {".".join(p.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__"): p
            for p in sorted(PACKAGE.rglob("*.py"))}


def floor(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def learner_part(module: str) -> str | None:
    """'jobs', 'commands' or 'model' for a module of a learner's folder; None for any other."""
    parts = module.split(".")
    if len(parts) < 4 or parts[1] != "learners":
        return None
    return parts[3] if parts[3] in ("jobs", "commands") else "model"


def learner_of(module: str) -> str | None:
    """The learner whose folder holds a module (None: a generic module)."""
    parts = module.split(".")
    return parts[2] if len(parts) > 2 and parts[1] == "learners" else None


def _type_only(tree: ast.AST) -> set[int]:
    """The ids of the nodes under `if TYPE_CHECKING:`: imports for annotations, none at run time."""
    return {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING"
            for stmt in node.body for n in ast.walk(stmt)}


def imports(path: Path) -> set[str]:
    """Every selfsup_grasp module a file imports, at the top or inside a function (not the
    annotations-only imports under `if TYPE_CHECKING:`)."""
    found = set()
    tree = ast.parse(path.read_text())
    skip = _type_only(tree)
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("selfsup_grasp"):
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("selfsup_grasp")}
    return found


def test_the_simulator_free_floors_import_without_pybullet():
    names = [m for m in modules() if floor(m) in SIMULATOR_FREE or learner_part(m) == "model"]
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
            part = learner_part(module)
            allowed = {"model": MODEL_SIDE, "jobs": BELOW_LEARNERS - {"cli"}, "commands": BELOW_LEARNERS}.get(part)
            if allowed is not None and theirs not in allowed and learner_of(target) != learner_of(module):
                wrong.append(f"{module} ({part} side) -> {target}")
            if part == "model" and learner_part(target) in ("jobs", "commands"):
                wrong.append(f"{module} (model side) -> {target}")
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
    from selfsup_grasp.learning.registry import learners

    return sorted(learners())


def test_no_module_outside_a_learner_names_it():
    """Nothing outside `learners/<name>/` imports a learner's code or names its modules (compare,
    bench, the robot tests, the campaigns, the table runner and the CLI reach every learner through
    the registries), and no learner imports another."""
    names = learner_names()
    assert names == ["gpd", "pinto_gupta", "s4g"]
    wrong = []
    for module, path in modules().items():
        mine = learner_of(module)
        text = path.read_text()
        for target in imports(path):
            theirs = learner_of(target)
            if theirs is not None and theirs != mine:
                wrong.append(f"{module} imports {target}")
        for name in names:
            if name != mine and (f"learners.{name}" in text or f"learners/{name}" in text):
                wrong.append(f"{module} names learners.{name}")
    assert not wrong, "modules that name a learner: " + "; ".join(sorted(set(wrong)))


def test_one_loader_imports_by_string():
    """`core.plugins.import_reference` is the one import by string: what the registries hold
    (checked below) and the plugins' entry points."""
    found = {m for m, p in modules().items() if "import_module(" in p.read_text() or "__import__(" in p.read_text()}
    assert found == {"selfsup_grasp.core.plugins"}


def _resolve(reference: str) -> tuple[str, object]:
    from selfsup_grasp.core.plugins import import_reference

    return reference.partition(":")[0], import_reference(reference)


def test_every_string_the_registries_import_resolves_on_its_floor():
    """Each plugin entry point, table module, command module, privileged provider and policy the
    registries hold by string exists, belongs to the learner that registered it, and sits on a
    floor its loader may import: policies on the simulator-free floors, table modules and
    providers on the pipeline floor, command modules on the CLI's."""
    from importlib.metadata import entry_points

    from selfsup_grasp.core.plugins import LEARNER_PLUGINS
    from selfsup_grasp.learning.registry import learners
    from selfsup_grasp.policies.registry import policies

    plugins = {e.name: e.value for e in entry_points(group=LEARNER_PLUGINS)}
    assert sorted(plugins) == learner_names()
    checked, wrong = 0, []

    def check(reference: str, owner: str | None, floors: set[str], what: str) -> None:
        nonlocal checked
        module, obj = _resolve(reference)
        checked += 1
        where = learner_part(module) or floor(module)
        if where not in floors:
            wrong.append(f"{what} {reference} is on floor {where}, not {sorted(floors)}")
        if owner is not None and learner_of(module) != owner:
            wrong.append(f"{what} {reference} is not {owner}'s")
        if ":" in reference and not callable(obj):
            wrong.append(f"{what} {reference} is not callable")

    for name, value in plugins.items():
        check(value, name, {"model"}, "plugin")
    for name, learner in learners().items():
        if learner.tables:
            check(learner.tables, name, {"jobs"}, "table module")
        if learner.commands:
            check(learner.commands, name, {"commands"}, "command module")
            assert callable(getattr(_resolve(learner.commands)[1], "add_commands", None)), learner.commands
        for provider in learner.privileged.values():
            check(provider, name, {"jobs"}, "privileged provider")
    for name, entry in policies().items():
        check(entry.entry_point, None, {"policies", "model"}, f"policy {name!r}")
    assert not wrong, "; ".join(wrong)
    assert checked > 20
