"""The shape of the package: data flows one way, no import cycle, no function too long to read.

DESIGN.md: a part may import only parts to its left, plus `selvla.core`; the study and the demo
orchestrate the parts and nothing below imports them. The imports are read from the source
(every `import` statement, at module level or inside a function, except annotation-only ones
under `if TYPE_CHECKING:`), so a function-local import cannot hide an edge.
"""

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "selvla"

LAYERS = ("core", "sim", "data", "labeling", "model", "train", "eval", "study", "demo", "serve")
"""Left to right: each may import the ones before it. The CLI and the package's own
`__init__` sit on top (the CLI finds its verbs by name, and `import selvla` registers the envs)."""
TOP = ("cli", "__init__")

MAX_FUNCTION_LINES = 80


def module_name(path: Path) -> str:
    parts = ("selvla", *path.relative_to(PACKAGE).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def part_of(module: str) -> str:
    """`selvla.eval.rollout` → `eval`; `selvla` (the package itself) → `__init__`."""
    names = module.split(".")
    return names[1] if len(names) > 1 else "__init__"


def is_type_checking_block(node: ast.AST) -> bool:
    if not isinstance(node, ast.If):
        return False
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def runtime_imports(tree: ast.AST, module: str, known: set[str]) -> Iterator[tuple[str, int]]:
    """(imported project module, line) for every import executed at some point at run time.

    `from package import submodule` depends on the submodule, not on the package's `__init__`
    (which is already importing when a module of its own does this).
    """
    for node in ast.iter_child_nodes(tree):
        if is_type_checking_block(node):
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against this module's package
                base = ".".join([*module.split(".")[: -node.level], *filter(None, [base])])
            for alias in node.names:
                submodule = f"{base}.{alias.name}"
                yield (submodule if submodule in known else base), node.lineno
        yield from runtime_imports(node, module, known)


def modules() -> dict[str, Path]:
    return {module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def import_graph() -> dict[str, set[tuple[str, int]]]:
    """Module → the project's modules it imports (with the line of the import)."""
    known = modules()
    graph: dict[str, set[tuple[str, int]]] = {}
    for name, path in known.items():
        tree = ast.parse(path.read_text(), str(path))
        graph[name] = {
            (target, line)
            for target, line in runtime_imports(tree, name, set(known))
            if target in known and target != name
        }
    return graph


def test_every_module_belongs_to_a_known_part():
    unknown = {part_of(m) for m in modules()} - set(LAYERS) - set(TOP)
    assert not unknown, f"parts missing from LAYERS: {sorted(unknown)}"


def test_a_part_imports_only_parts_to_its_left():
    order = {part: i for i, part in enumerate(LAYERS)}
    wrong = []
    for module, targets in import_graph().items():
        source = part_of(module)
        if source in TOP:
            continue
        for target, line in sorted(targets):
            if target == "selvla":
                wrong.append(f"{module}:{line} imports the package root")
                continue
            destination = part_of(target)
            if destination in TOP or order[destination] > order[source]:
                wrong.append(f"{module}:{line} imports {target} ({source} → {destination})")
    assert not wrong, "imports against the data flow:\n" + "\n".join(wrong)


def test_no_import_cycle():
    graph = {m: {t for t, _ in targets} for m, targets in import_graph().items()}
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done
    cycles: list[list[str]] = []

    def visit(module: str, path: list[str]) -> None:
        state[module] = 1
        for target in sorted(graph[module]):
            if state.get(target) == 1:
                cycles.append([*path[path.index(target) :], target])
            elif target not in state:
                visit(target, [*path, target])
        state[module] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert not cycles, "import cycles:\n" + "\n".join(" → ".join(c) for c in cycles)


def long_functions() -> Iterator[str]:
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                assert node.end_lineno is not None
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    yield f"{path.relative_to(PACKAGE)}:{node.lineno} {node.name} ({lines} lines)"


def test_no_function_is_longer_than_a_screen():
    too_long = list(long_functions())
    assert not too_long, f"functions over {MAX_FUNCTION_LINES} lines:\n" + "\n".join(too_long)


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from selvla.eval.rollout import x\n", {"selvla.eval.rollout"}),
        ("def f():\n    import selvla.train\n", {"selvla.train"}),
        ("if TYPE_CHECKING:\n    from selvla.model import Policy\n", set()),
        ("from selvla.model import Policy\n", {"selvla.model"}),
        ("from . import atomic, bench\n", {"selvla.core.atomic", "selvla.core"}),
    ],
)
def test_the_import_reader_sees_what_python_runs(source, expected):
    known = {"selvla.core", "selvla.core.atomic", "selvla.eval.rollout", "selvla.model"}
    tree = ast.parse(source)
    found = {name for name, _ in runtime_imports(tree, "selvla.core.strict_json", known)}
    assert found == expected
