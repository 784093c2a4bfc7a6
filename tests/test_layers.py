"""The package's layering, read from the source (no imports run): every module imports only
from its own layer or the layers below, and the import graph has no cycles.

    0 infrastructure   hybrid_assembly/{__init__, paths, _xla, compat, configs}.py
    1 robot            hybrid_assembly/robot/   arm, controller, fail-safe, action spaces, reward
    2 task             envs/                    the MJX envs (installed as hybrid_assembly.envs): the
                                                registry, the task-neutral insertion env, cell and
                                                uncertainty, and one folder per task
    3 sim              hybrid_assembly/sim/     rollout, scripted paths, env tools, steps/s bench
    4 imitation        hybrid_assembly/imitation/  demos, relabeling, skill, hierarchy, guidance
    5 learning         hybrid_assembly/learning/   SAC, policy, trainer, checkpoints, runs, sweeps, loggers
    6 deployment       hybrid_assembly/deployment/ bundles, the CPU deployment wrapper
    7 applications     hybrid_assembly/cli/ (the command line), experiments/

Within the task layer, the shared modules import no task folder and no task folder imports
another: a task is its folder plus its entry in the registry (``envs.TASKS``).
"""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
RANK = {"robot": 1, "envs": 2, "sim": 3, "imitation": 4, "learning": 5, "deployment": 6, "experiments": 7}
INFRA = {"paths", "_xla", "compat", "configs", "__init__"}


def _module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[0] in ("envs", "experiments"):
        parts = ["hybrid_assembly"] + parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _rank(module: str) -> int:
    parts = module.split(".")
    if parts[0] != "hybrid_assembly":
        raise ValueError(module)
    if len(parts) == 1 or parts[1] in INFRA:
        return 0
    if parts[1] == "cli":
        return 7
    if parts[1] not in RANK:
        raise AssertionError(f"{module} sits in no layer (a flat module outside the layer folders?)")
    return RANK[parts[1]]


def _sources():
    for folder in ("hybrid_assembly", "envs", "experiments"):
        for p in sorted((ROOT / folder).rglob("*.py")):
            if "__pycache__" not in p.parts:
                yield p


def _imports(path: pathlib.Path, known: set[str]) -> set[str]:
    """The package modules a file imports anywhere in it (lazy imports inside functions too)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("hybrid_assembly")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("hybrid_assembly"):
            for a in node.names:  # `from pkg import module` imports the module; else the package itself
                full = f"{node.module}.{a.name}"
                out.add(full if full in known else node.module)
    return out


def _graph():
    mods = {_module_name(p): p for p in _sources()}
    return {m: {i for i in _imports(p, set(mods)) if i != m} for m, p in mods.items()}


def test_every_module_imports_only_its_layer_or_below():
    graph = _graph()
    assert len(graph) > 30
    bad = [f"{m} (layer {_rank(m)}) imports {i} (layer {_rank(i)})" for m, deps in graph.items() for i in deps
           if _rank(i) > _rank(m)]
    assert not bad, "\n".join(bad)
    # Bundles are below the deployment wrapper that loads them (they imported each other once).
    assert "hybrid_assembly.deployment.deploy" not in graph["hybrid_assembly.deployment.bundle"]
    # The checkpoint store is below the run driver that writes through it.
    assert "hybrid_assembly.learning.runs" not in graph["hybrid_assembly.learning.checkpoints"]


def test_the_import_graph_has_no_cycles():
    graph = _graph()
    # A package's __init__ importing its own submodules is how packages re-export; not a cycle.
    deps = {m: {i for i in d if not m.startswith(i + ".") and i in graph} for m, d in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for i in sorted(deps[m]):
            if state.get(i) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(i):] + [i]))
            if i not in state:
                visit(i)
        stack.pop()
        state[m] = 2

    for m in sorted(deps):
        if m not in state:
            visit(m)


def test_the_shared_env_modules_know_no_task_and_tasks_know_no_other_task():
    graph = _graph()
    tasks = sorted(p.parent.name for p in (ROOT / "envs").glob("*/__init__.py"))
    assert {"l_insertion", "condenser", "hdmi"} <= set(tasks)

    def task_of(m):
        return next((t for t in tasks if m == f"hybrid_assembly.envs.{t}" or m.startswith(f"hybrid_assembly.envs.{t}.")), None)

    shared = [m for m in graph if m.startswith("hybrid_assembly.envs.") and task_of(m) is None]
    assert {"hybrid_assembly.envs.insertion", "hybrid_assembly.envs.cell", "hybrid_assembly.envs.uncertainty"} <= set(shared)
    bad = [f"{m} imports {i}" for m in shared for i in graph[m] if task_of(i) is not None]
    bad += [f"{m} imports {i}" for m in graph if task_of(m) is not None for i in graph[m]
            if task_of(i) not in (None, task_of(m))]
    assert not bad, "\n".join(bad)


def test_no_module_uses_another_modules_private_names():
    """A name with a leading underscore is its module's own: no other module of the package imports
    it or reads it as ``module._name`` (a public name says what other modules may rely on)."""
    mods = {_module_name(p): p for p in _sources()}
    bad = []
    for m, path in mods.items():
        tree = ast.parse(path.read_text())
        bound = {}  # local name -> the package module it is bound to
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("hybrid_assembly"):
                for a in node.names:
                    full = f"{node.module}.{a.name}"
                    if full in mods:
                        bound[a.asname or a.name] = full
                    elif a.name.startswith("_") and not a.name.startswith("__") and node.module != m:
                        bad.append(f"{m} imports {node.module}.{a.name}")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in mods and a.asname:
                        bound[a.asname] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in bound
                    and bound[node.value.id] != m and node.attr.startswith("_") and not node.attr.startswith("__")):
                bad.append(f"{m}:{node.lineno} reads {bound[node.value.id]}.{node.attr}")
    assert not bad, "\n".join(bad)
