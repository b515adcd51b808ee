"""The package's layout, read from its imports: dependencies point one way.

Every ``import`` of a contiplan module anywhere in a module counts, at the top or inside a
function (a lazy import is a dependency all the same); only imports for type checkers
(under ``if TYPE_CHECKING:``) do not.
"""

from __future__ import annotations

import ast
from pathlib import Path

SOURCE = Path(__file__).resolve().parents[1] / "src"


def modules() -> dict[str, Path]:
    out = {}
    for path in (SOURCE / "contiplan").rglob("*.py"):
        parts = path.relative_to(SOURCE).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _runtime_nodes(tree: ast.AST):
    """Every node, except those under ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            typing_only = isinstance(child, ast.If) and (
                (isinstance(child.test, ast.Name) and child.test.id == "TYPE_CHECKING")
                or (isinstance(child.test, ast.Attribute) and child.test.attr == "TYPE_CHECKING")
            )
            if not typing_only:
                stack.append(child)


def imports() -> dict[str, set[str]]:
    """For each contiplan module, the contiplan modules it imports."""
    known = modules()
    graph: dict[str, set[str]] = {}
    for name, path in known.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found: set[str] = set()
        for node in _runtime_nodes(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                targets = [f"{base}.{alias.name}" for alias in node.names] + [base]
            else:
                continue
            found |= {t for t in targets if t in known and t != name}
        graph[name] = found
    return graph


def test_no_library_module_imports_the_command_line():
    graph = imports()
    offenders = sorted(
        name
        for name, deps in graph.items()
        if not (name == "contiplan.cli" or name.startswith("contiplan.cli."))
        and name != "contiplan.__main__"
        and any(d == "contiplan.cli" or d.startswith("contiplan.cli.") for d in deps)
    )
    assert offenders == []


def test_no_two_modules_import_each_other_even_through_others():
    """No cycle of any length (a package importing its own modules is not a cycle)."""
    graph = {
        name: {d for d in deps if not d.startswith(name + ".")} for name, deps in imports().items()
    }
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, trail: list[str]) -> None:
        state[node] = 1
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                cycles.append(trail[trail.index(dep) :] + [dep])
            elif dep not in state:
                visit(dep, [*trail, dep])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    assert cycles == []


def _reach(graph: dict[str, set[str]], name: str) -> set[str]:
    seen: set[str] = set()
    stack = [name]
    while stack:
        for dep in graph[stack.pop()]:
            if dep not in seen:
                seen.add(dep)
                stack.append(dep)
    return seen


def test_leaf_modules_stay_leaves():
    """Records, output files, validation, errors and trajectories need no planner, kernel,
    figure or command line."""
    graph = imports()
    heavy = ("contiplan.kernels", "contiplan.pipeline", "contiplan.planning.planners",
             "contiplan.viz", "contiplan.cli", "contiplan.sim",
             "contiplan.planning.problem")  # fmt: skip
    for leaf in ("contiplan.io.records", "contiplan.io.outputs", "contiplan.validate",
                 "contiplan.errors", "contiplan.planning.trajectory"):  # fmt: skip
        pulled = {m for m in _reach(graph, leaf) if any(m == h or m.startswith(h + ".")
                                                        for h in heavy)}  # fmt: skip
        assert pulled == set(), (leaf, pulled)


#: The top-level packages and modules, lowest first: each may import only those before it.
LAYERS = ("errors", "validate", "robot", "scene", "kernels", "planning", "io", "client",
          "pipeline", "control", "dynamic", "sim", "bench", "viz", "service", "cli")  # fmt: skip


def _top(name: str) -> str:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_packages_depend_one_way():
    """A package imports only packages below it in LAYERS (the package's own ``__init__``
    and ``__main__`` are the front doors, above everything)."""
    against = [
        f"{name} -> {dep}"
        for name, deps in imports().items()
        if _top(name) not in ("", "__main__")
        for dep in deps
        if _top(dep) != _top(name)
        and (_top(dep) not in LAYERS or LAYERS.index(_top(dep)) > LAYERS.index(_top(name)))
    ]
    assert against == []


def test_the_top_level_is_a_short_list_of_concerns():
    """At most sixteen concerns at the top (besides the front doors ``__init__`` and
    ``__main__``), every one of them in LAYERS; data folders hold no code."""
    package = SOURCE / "contiplan"
    entries = {p.stem for p in package.iterdir()
               if (p.suffix == ".py" or (p / "__init__.py").exists())
               and p.stem not in ("__init__", "__main__")}  # fmt: skip
    assert entries == set(LAYERS)
    assert len(entries) <= 16
    plain = {p.stem for p in package.glob("*.py")} - {"__init__", "__main__"}
    assert plain == {"errors", "validate", "pipeline", "client"}


#: The longest a module may be [lines]: past it, a module has more than one job.
MODULE_LINES = 600


def test_no_module_is_over_the_line_limit():
    lines = {name: len(path.read_text(encoding="utf-8").splitlines())
             for name, path in modules().items()}  # fmt: skip
    long = {name: n for name, n in lines.items() if n > MODULE_LINES}
    assert long == {}


def test_drawing_a_saved_plan_imports_no_planner_and_no_numba():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import contiplan.io.records, contiplan.viz.figures, contiplan.viz.report\n"
        "assert 'numba' not in sys.modules, 'numba'\n"
        "assert 'contiplan.planning.planners' not in sys.modules, 'planners'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr


#: Names the compiled model and its parts go by in the planners and elsewhere.
MODEL_NAMES = {"model", "shapes", "gains", "params", "work", "members", "args"}


def test_no_index_into_the_compiled_model_outside_the_kernels():
    """Outside ``contiplan.kernels`` the model is read by field (``model.body.lengths``),
    never by position (``model[0]``, ``shapes[5]``)."""
    found = []
    for name, path in modules().items():
        if name == "contiplan.kernels" or name.startswith("contiplan.kernels."):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not (
                isinstance(node, ast.Subscript)
                and isinstance(node.slice, ast.Constant)
                and isinstance(node.ctx, ast.Load)
            ):  # a shape's pack() writes its layout
                continue
            target = node.value
            label = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
            if label in MODEL_NAMES and isinstance(node.slice.value, int):
                found.append(f"{name}:{node.lineno} {label}[{node.slice.value}]")
    assert found == []


def test_each_shape_kind_code_is_defined_once_on_its_class():
    """A kind code is an int given to ``kind`` in a shape's class body, nowhere else; the
    compiled dispatch takes its codes from the classes; closed-form kinds are unique."""
    from contiplan.scene import meshes, point_clouds  # noqa: F401  (register their classes)
    from contiplan.scene.shapes import SHAPES, Shape

    literal_kinds = []
    for name, path in modules().items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                for item in node.body:
                    if (
                        isinstance(item, ast.AnnAssign)
                        and isinstance(item.target, ast.Name)
                        and item.target.id == "kind"
                        and isinstance(item.value, ast.Constant)
                    ):
                        literal_kinds.append((item.value.value, f"{name}.{node.name}"))
        for item in tree.body:  # no module-level int constants named like kinds
            values = item.value.elts if isinstance(getattr(item, "value", None), ast.Tuple) else [
                getattr(item, "value", None)]  # fmt: skip
            if isinstance(item, ast.Assign) and all(isinstance(v, ast.Constant) for v in values):
                names = [t.id for t in item.targets if isinstance(t, ast.Name)]
                names += [e.id for t in item.targets if isinstance(t, ast.Tuple)
                          for e in t.elts if isinstance(e, ast.Name)]  # fmt: skip
                assert not {"CAPSULE", "BOX", "TUBE", "GRID"} & set(names), (name, names)
    codes = [code for code, _ in literal_kinds]
    assert len(codes) == len(set(codes)), literal_kinds
    closed = [cls.kind for cls in SHAPES.values() if cls.kind != Shape.kind]
    assert len(closed) == len(set(closed))


def test_the_client_imports_no_planner_and_no_numba():
    """A notebook imports the service's client: it must start fast."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import contiplan.client\n"
        "assert 'numba' not in sys.modules, 'numba'\n"
        "assert 'contiplan.planning.planners' not in sys.modules, 'planners'\n"
        "assert 'fastapi' not in sys.modules, 'fastapi'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr


def test_the_command_line_starts_without_the_service():
    """``contiplan --help`` imports neither FastAPI nor uvicorn."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from click.testing import CliRunner\n"
        "from contiplan.cli import main\n"
        "assert CliRunner().invoke(main, ['--help']).exit_code == 0\n"
        "assert CliRunner().invoke(main, ['serve', '--help']).exit_code == 0\n"
        "assert 'fastapi' not in sys.modules and 'uvicorn' not in sys.modules\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
