"""The layering of docs/architecture.md, checked on the source: what may import what, no cycles, no hidden imports."""

from __future__ import annotations

import ast
import io
import re
import tokenize
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "hilgait"

# Lowest first. A module may import its own layer and the layers below it, never one above.
LAYERS = (
    ("hilgait.errors", "hilgait.clock", "hilgait.morphology", "hilgait.atomic"),
    ("hilgait.gait", "hilgait.optimizer"),
    ("hilgait.robot",),
    ("hilgait.calibration",),
    ("hilgait.trial",),
    ("hilgait.sim_twin",),
    ("hilgait.trials.session",),
    ("hilgait.trials.evaluation",),
    ("hilgait.trials.app",),
    ("hilgait.commands", "hilgait.cli", "hilgait.__main__"),
)
LAZY_OK = ("hilgait.commands", "hilgait.cli")  # import the library inside functions, so `hilgait --help` stays fast


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> tuple[set[str], set[str]]:
    """(hilgait modules imported at the top, hilgait modules imported inside functions or classes)."""
    tree = ast.parse(path.read_text())
    top: set[str] = set()
    nested: set[str] = set()

    def names(node: ast.AST) -> list[str]:
        if isinstance(node, ast.Import):
            return [a.name for a in node.names]
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            return [node.module]
        return []

    for node in tree.body:
        top.update(n for n in names(node) if n.startswith("hilgait"))
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            for inner in ast.walk(node):
                nested.update(n for n in names(inner) if n.startswith("hilgait"))
    return top, nested


def _layer(module: str) -> int:
    for i, group in enumerate(LAYERS):
        if any(module == g or module.startswith(g + ".") for g in group):
            return i
    if module in ("hilgait", "hilgait.trials"):
        return -1  # package docstrings only
    raise AssertionError(f"{module} is in no layer of docs/architecture.md: add it there and here")


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}
GRAPH = {m: _imports(p) for m, p in MODULES.items()}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_a_module_imports_only_its_own_layer_and_below(module: str) -> None:
    top, nested = GRAPH[module]
    here = _layer(module)
    upward = sorted(m for m in top | nested if _layer(m) > here)
    assert not upward, f"{module} (layer {here}) imports {upward} from a higher layer"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if not m.startswith(LAZY_OK)))
def test_library_modules_import_each_other_at_the_top(module: str) -> None:
    _, nested = GRAPH[module]
    assert not nested, f"{module} imports {sorted(nested)} inside a function: import at the top (a cycle? move the shared part down a layer)"


def test_no_import_cycles() -> None:
    def resolve(name: str) -> str | None:
        while name and name not in MODULES:
            name = name.rpartition(".")[0]
        return name or None

    edges = {m: {r for n in GRAPH[m][0] if (r := resolve(n)) and r != m} for m in MODULES}
    state: dict[str, int] = {}  # 1 = on the stack, 2 = done

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(edges[m]):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*path[path.index(n):], n]))
            if n not in state:
                visit(n, [*path, n])
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            visit(m, [m])


COMMANDS = sorted(m for m in MODULES if m.startswith("hilgait.commands"))
SESSION_COMMANDS = ("hilgait.commands.evolve", "hilgait.commands.dry_run")


@pytest.mark.parametrize("module", COMMANDS)
def test_commands_parse_and_call_the_app_layer(module: str) -> None:
    """A command module parses arguments and calls trials/app: it never reaches past it to the robot or the twin."""
    top, nested = GRAPH[module]
    below = sorted(m for m in top | nested if m.startswith(("hilgait.robot", "hilgait.sim_twin", "hilgait.calibration")))
    assert not below, f"{module} imports {below}: move that work into a function of hilgait.trials.app"


@pytest.mark.parametrize("module", SESSION_COMMANDS)
def test_session_flags_are_declared_once(module: str) -> None:
    """The commands that start a session take their setting flags from add_session_flags, never declare their own."""
    source = MODULES[module].read_text()
    assert "add_session_flags(" in source
    for flag in ("--morphology", "--optimizer", "--pop", "--gens", "--periods", "--warmup", "--seed", "--rewalk", "--budget", "--prior"):
        assert f'"{flag}"' not in source, f"{module} declares {flag} itself: add_session_flags has it"


# Every ``hilgait.`` dotted name and every ``hilgait/...`` path written in prose (docstrings, comments, docs/*.md,
# README.md) names something that is there: a module, a module's attribute (a class's member), a file or a folder.
DOTTED = re.compile(r"(?<![\w./-])hilgait(?:\.[A-Za-z_]\w*)+")
PATH = re.compile(r"(?<![\w./-])hilgait/[\w./-]*")


def _prose(path: Path) -> Iterator[tuple[int, str]]:
    """(line, text) of every comment and docstring of a Python file; the whole text of a Markdown file, line by line."""
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".md":
        yield from enumerate(text.splitlines(), start=1)
        return
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type == tokenize.COMMENT:
            yield tok.start[0], tok.string
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node, clean=False)
            if doc is not None:
                yield node.body[0].lineno, doc


def _defined(body: list[ast.stmt]) -> set[str]:
    """The names a module or class body defines: functions, classes, assignments and imports."""
    names: set[str] = set()
    for node in body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
            names.update(e.id for t in node.targets if isinstance(t, ast.Tuple) for e in t.elts if isinstance(e, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
    return names


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        module = MODULES.get(".".join(parts[:cut]))
        if module is None:
            continue
        body = ast.parse(module.read_text(encoding="utf-8")).body
        for name in parts[cut:]:
            if name not in _defined(body):
                return False
            node = next((n for n in body if isinstance(n, ast.ClassDef) and n.name == name), None)
            if node is None:
                return True  # a function's or a value's attribute: not followed further
            body = node.body
        return True
    return False


def _named(text: str) -> Iterator[tuple[str, bool]]:
    """(what prose names, whether it is there) for each dotted name and path in ``text``."""
    for m in DOTTED.finditer(text):
        yield m.group(), _resolves(m.group())
    for m in PATH.finditer(text):
        path = m.group().split(":")[0].rstrip(".,;)")
        if "..." in path or "*" in path or "<" in path:
            continue
        yield path, (ROOT.parent / path).exists()


PROSE = sorted([*ROOT.rglob("*.py"), *(ROOT.parent / "docs").glob("*.md"), ROOT.parent / "README.md"])


@pytest.mark.parametrize("path", PROSE, ids=lambda p: str(p.relative_to(ROOT.parent)))
def test_names_in_docstrings_comments_and_docs_are_there(path: Path) -> None:
    stale = sorted({f"line {line}: {name}" for line, text in _prose(path) for name, ok in _named(text) if not ok})
    assert not stale, f"{path.relative_to(ROOT.parent)} names what is not there (a module, attribute, file or folder): {stale}"
