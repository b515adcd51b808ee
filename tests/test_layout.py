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


# Records are read by name: the position rule.
#
# A subscript by an integer literal (``x[3]``, ``x[-1]``; not a slice, not a tuple of indices
# such as ``a[i, 3]``) reads a field by its position. It is forbidden on a *record*, anywhere
# in src/contiplan; a record is
#   1. a name bound, in the function at hand, to a record where one is made: a
#      call of a ``NamedTuple`` class defined in contiplan or of ``wire``, or ``np.array`` /
#      ``np.asarray`` of such a call or of a list or tuple display (values packed into an
#      array); inside a compiled function also a tuple display;
#   2. the model and its wire form, as a name or an attribute (``problem.kernel.model``,
#      ``wired``); a record's field annotated with another record class (``body``,
#      ``shapes``, ``gains``, ...) as an attribute of a record (``model.gains``), and inside a
#      compiled function as a name too;
#   3. a parameter of a compiled function (numba-decorated) that is starred (``*members``:
#      numba passes a tuple) or that the function unpacks into a record class
#      (``_Search(*search)``: the record's wire form);
#   4. inside a compiled function, a row of a record's table: a name bound to a subscript of
#      a record's field (``p = shapes.params[s]``), or of a name bound to one
#      (``params = shapes.params`` ... ``p = params[s]``): a packed row of parameters;
#   5. a parameter that receives a record: a function of the same module called with a record
#      as a positional argument, or with a starred record (then every parameter from there
#      on), followed to a fixed point (a starred tuple display of known length before it,
#      ``*nodes`` with ``nodes = (a, b)``, counts its length; after one of unknown length
#      the positions are unknown and not followed).
# Outside the rule are arrays whose positions are their meaning: a configuration's joints
# (``q[0]``, a stage's s), a point's coordinates (``c[2]``), an array's shape
# (``qs.shape[0]``), a path's first row (``path[0]``), the bottom of a stack (``lo[0]``).
# Columns of a table read by a tuple of indices (``grid_meta[g, 3]``, like ``disks[row, 0]``)
# are outside the rule too.
# The one function that packs a record builds it by name (``_Search(step0=...)``) and needs
# no subscript, so the rule has no exception.


def _record_classes(trees: dict[str, ast.AST]) -> tuple[set[str], set[str]]:
    """(the NamedTuple classes defined in contiplan, their fields annotated with one)."""
    classes: dict[str, ast.ClassDef] = {}
    for tree in trees.values():
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and any(
                (isinstance(b, ast.Name) and b.id == "NamedTuple")
                or (isinstance(b, ast.Attribute) and b.attr == "NamedTuple")
                for b in node.bases
            ):
                classes[node.name] = node
    parts = set()
    for node in classes.values():
        for item in node.body:
            if isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
                annotation = item.annotation
                label = annotation.value if isinstance(annotation, ast.Constant) else (
                    getattr(annotation, "id", ""))  # fmt: skip
                if label in classes:
                    parts.add(item.target.id)
    return set(classes), parts


def _compiled_decorators(tree: ast.AST) -> set[str]:
    """Names that stand for numba's decorators in a module: ``jit`` and ``inline`` (from
    contiplan.kernels.model) and any module-level name bound to a ``numba.njit(...)`` call."""
    names = {"jit", "inline"}
    for item in getattr(tree, "body", []):
        value = getattr(item, "value", None)
        if (
            isinstance(item, (ast.Assign, ast.AnnAssign))
            and isinstance(value, ast.Call)
            and ("njit" in ast.unparse(value.func) or "numba.jit" in ast.unparse(value.func))
        ):
            targets = item.targets if isinstance(item, ast.Assign) else [item.target]
            names |= {t.id for t in targets if isinstance(t, ast.Name)}
    return names


def _is_compiled(fn: ast.FunctionDef, decorators: set[str]) -> bool:
    for d in fn.decorator_list:
        head = d.func if isinstance(d, ast.Call) else d
        if (isinstance(head, ast.Name) and head.id in decorators) or "njit" in ast.unparse(head):
            return True
    return False


def _makes_record(value: ast.AST, classes: set[str], compiled: bool) -> bool:
    """Whether an expression makes a record (rule 1)."""
    if compiled and isinstance(value, ast.Tuple):
        return True
    if not isinstance(value, ast.Call):
        return False
    name = ast.unparse(value.func)
    if name in classes or name == "wire" or name.endswith(".wire"):
        return True
    if name in ("np.array", "np.asarray", "numpy.array", "numpy.asarray") and value.args:
        first = value.args[0]
        return isinstance(first, (ast.List, ast.Tuple)) or _makes_record(first, classes, False)
    return False


def _tuple_sizes(fn: ast.FunctionDef) -> dict[str, int]:
    """The names a function binds to tuple displays, and their lengths."""
    sizes = {}
    for node in ast.walk(fn):
        if not isinstance(node, ast.Assign) or len(node.targets) != 1:
            continue
        target, value = node.targets[0], node.value
        pairs = [(target, value)]
        if isinstance(target, ast.Tuple) and isinstance(value, ast.Tuple):
            pairs = list(zip(target.elts, value.elts, strict=False))
        for t, v in pairs:
            if isinstance(t, ast.Name) and isinstance(v, ast.Tuple):
                sizes[t.id] = len(v.elts)
    return sizes


def _is_int_literal(node: ast.AST) -> bool:
    """``3`` or ``-1``."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        node = node.operand
    return isinstance(node, ast.Constant) and type(node.value) is int


def _is_record(node: ast.AST, records: set[str], parts: set[str]) -> bool:
    """Whether an expression is a record: a name in ``records``, or an attribute that rule 2
    names (``parts``: the fields that hold records)."""
    if isinstance(node, ast.Name):
        return node.id in records
    if isinstance(node, ast.Attribute):
        return node.attr in _MODEL or (node.attr in parts
                                       and _is_record(node.value, records, parts))  # fmt: skip
    return False


#: The model and its wire form go by these names everywhere (rule 2).
_MODEL = {"model", "wired"}


def _bindings(fn: ast.FunctionDef):
    """(name, value) of every plain assignment in a function, tuples paired element-wise."""
    for node in ast.walk(fn):
        if isinstance(node, ast.Assign):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    yield target.id, node.value
                elif isinstance(target, ast.Tuple) and isinstance(node.value, ast.Tuple):
                    for t, v in zip(target.elts, node.value.elts, strict=False):
                        if isinstance(t, ast.Name):
                            yield t.id, v


def _is_row(node: ast.AST, tables: set[str], records: set[str], parts: set[str]) -> bool:
    """Rule 4: whether an expression is a row of a record's table (``params[s]`` of a name
    in ``tables``, or ``shapes.params[s]``)."""
    if not isinstance(node, ast.Subscript):
        return False
    table = node.value
    return (isinstance(table, ast.Name) and table.id in tables) or (
        isinstance(table, ast.Attribute) and _is_record(table.value, records, parts)
    )


def _tables(fn: ast.FunctionDef, records: set[str], parts: set[str]) -> set[str]:
    """The names a function binds to a record's field (``params = shapes.params``)."""
    return {
        name
        for name, value in _bindings(fn)
        if isinstance(value, ast.Attribute) and _is_record(value.value, records, parts)
    }


def _rows(fn: ast.FunctionDef, records: set[str], parts: set[str]) -> set[str]:
    """Rule 4: the names a compiled function holds rows of a record's table by."""
    tables = _tables(fn, records, parts)
    return {name for name, value in _bindings(fn) if _is_row(value, tables, records, parts)}


def _own_records(
    fn: ast.FunctionDef, classes: set[str], parts: set[str], compiled: bool
) -> set[str]:
    """The names a function holds records by, before any call is followed (rules 1-4)."""
    own = set(_MODEL) | (parts if compiled else set())
    if compiled and fn.args.vararg:
        own.add(fn.args.vararg.arg)
    own |= {name for name, value in _bindings(fn) if _makes_record(value, classes, compiled)}
    for node in ast.walk(fn):
        if compiled and isinstance(node, ast.Call) and ast.unparse(node.func) in classes:
            own |= {a.value.id for a in node.args
                    if isinstance(a, ast.Starred) and isinstance(a.value, ast.Name)}  # fmt: skip
    return own | (_rows(fn, own, parts) if compiled else set())


def _receivers(call: ast.Call, callee: ast.FunctionDef, is_record, sizes: dict[str, int]):
    """The callee's parameters that a call passes records to (rule 5)."""
    params = [a.arg for a in callee.args.posonlyargs + callee.args.args]
    vararg = [callee.args.vararg.arg] if callee.args.vararg else []
    i = 0
    for arg in call.args:
        starred = isinstance(arg, ast.Starred)
        inner = arg.value if starred else arg
        if is_record(inner):
            yield from (params[i:] + vararg if starred else params[i : i + 1] or vararg)
            if starred:
                return
        elif starred:
            size = sizes.get(getattr(inner, "id", ""))
            if size is None:
                return  # the positions after it are unknown
            i += size - 1
        i += 1


def _follow_calls(
    functions: dict[str, ast.FunctionDef],
    scopes: dict[str, set[str]],
    classes: set[str],
    parts: set[str],
) -> bool:
    """One round of rule 5 over a module's calls; whether it found a new record."""
    changed = False
    for name, fn in functions.items():
        sizes = _tuple_sizes(fn)
        tables = _tables(fn, scopes[name], parts)

        def is_record(node: ast.AST, records: set[str] = scopes[name], tables=tables) -> bool:
            return (
                _is_record(node, records, parts)
                or _makes_record(node, classes, False)
                or _is_row(node, tables, records, parts)
            )

        for call in ast.walk(fn):
            if isinstance(call, ast.Call) and isinstance(call.func, ast.Name):
                callee = functions.get(call.func.id)
                if callee is not None:
                    new = set(_receivers(call, callee, is_record, sizes)) - scopes[callee.name]
                    changed |= bool(new)
                    scopes[callee.name] |= new
    return changed


def position_reads(trees: dict[str, ast.AST]) -> list[str]:
    """Every integer-literal subscript of a record (see the rule above), as
    ``module:line function x[k]``."""
    classes, parts = _record_classes(trees)
    found = []
    for module, tree in trees.items():
        decorators = _compiled_decorators(tree)
        functions = {f.name: f for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)}
        scopes = {name: _own_records(fn, classes, parts, _is_compiled(fn, decorators))
                  for name, fn in functions.items()}  # fmt: skip
        while _follow_calls(functions, scopes, classes, parts):  # rule 5, to a fixed point
            pass
        found += [f"{module}:{node.lineno} {name} {ast.unparse(node)}"
                  for name, fn in functions.items() for node in ast.walk(fn)
                  if isinstance(node, ast.Subscript) and _is_int_literal(node.slice)
                  and _is_record(node.value, scopes[name], parts)]  # fmt: skip
    return sorted(found)


def _trees() -> dict[str, ast.AST]:
    return {name: ast.parse(path.read_text(encoding="utf-8")) for name, path in modules().items()}


def test_no_record_is_read_by_position():
    """The compiled model, the planners' options and every other record crossing into
    compiled code are read by field, in all of contiplan (the rule above)."""
    assert position_reads(_trees()) == []


#: What the position rule was written against: a model rebuilt from positional members
#: (``gains[0]``), options packed into an array and read back by digit (``p[13]``,
#: ``packed[2]``), a tuple of bounds and a shape's packed row read by position; beside them,
#: position reads that are fine (a configuration's stage coordinate, an array's shape, a
#: path's first row).
_PACKED_BY_POSITION = """
import numba
import numpy as np
from typing import NamedTuple

class Gains(NamedTuple):
    k_a: float
    k_r: float

class Shapes(NamedTuple):
    params: np.ndarray

class Model(NamedTuple):
    gains: Gains
    shapes: Shapes
    target: np.ndarray

class _Search(NamedTuple):
    step0: float
    budget: int

@numba.njit(cache=True)
def assemble(target, gains):
    return Model(Gains(gains[0], gains[1]), target)

@numba.njit(cache=True)
def _loop(path, packed, lower, upper, *members):
    model = assemble(*members)
    params = _search(packed)
    bounds = (lower, upper)
    return _step(path[0], bounds) + path.shape[0] + params.step0 + model.gains.k_a

@numba.njit(cache=True)
def _search(p):
    return _Search(p[0], int(p[1]))

@numba.njit(cache=True)
def _step(q, bounds):
    return q[0] + bounds[0][0]

@numba.njit(cache=True)
def gap(shapes, x):
    params = shapes.params
    for s in range(params.shape[0]):
        x += _radius(params[s]) + _radius(shapes.params[s])
        row = params[s]
        x -= row[3]
    return x

@numba.njit(cache=True)
def _radius(p):
    return p[6]

@numba.njit(cache=True)
def _connect(nodes_a, nodes_b, packed):
    return nodes_a[0] + nodes_b[0] + packed[0]

def plan(options, path, lower, upper, members):
    params = np.array(_Search(options.step0, options.budget), dtype=np.float64)
    tree = np.array([options.step, 1.0, options.budget], dtype=float)
    nodes = (path, path)
    return _loop(path, params, lower, upper, *members), tree[2], _connect(*nodes, tree)
"""


def test_the_position_rule_finds_packed_records_and_passes_coordinates():
    found = position_reads({"old": ast.parse(_PACKED_BY_POSITION)})
    assert sorted(f.split(" ", 2)[2] for f in found) == sorted([
        "gains[0]", "gains[1]", "p[0]", "p[1]", "bounds[0]", "packed[0]", "tree[2]", "row[3]",
        "p[6]",
    ])  # fmt: skip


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
