"""The package's import graph: no cycles, and a core that imports only numpy, scipy and stdlib."""

import ast
from pathlib import Path
import sys

PACKAGE = Path(__file__).resolve().parents[1] / 'formation_ros'
CORE_ALLOWED = {'numpy', 'scipy'}


def module_name(path: Path) -> str:
    """The dotted module name of a source file under the package."""
    parts = path.relative_to(PACKAGE.parent).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def imported(tree: ast.Module, name: str, is_package: bool) -> set[str]:
    """Every module an import statement anywhere in the tree names, relative ones resolved.

    Imports inside functions and `if TYPE_CHECKING:` blocks count: each is a dependency.
    """
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split('.')
                base = base[:len(base) - node.level + (1 if is_package else 0)]
                prefix = '.'.join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module
            found.add(prefix)
            found.update(f'{prefix}.{alias.name}' for alias in node.names)
    return found


def import_graph() -> dict[str, set[str]]:
    """Module -> every name its imports name (modules, and module.name for `from` imports)."""
    sources = {module_name(path): path for path in PACKAGE.rglob('*.py')}
    graph = {}
    for name, path in sources.items():
        tree = ast.parse(path.read_text(encoding='utf-8'), str(path))
        graph[name] = imported(tree, name, path.name == '__init__.py')
    return graph


def package_edges(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The graph restricted to the package's own modules (`from a import b`: a.b if a module)."""
    return {name: {target for target in targets if target in graph and target != name}
            for name, targets in graph.items()}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(edges[node]):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(set(component))

    for node in sorted(edges):
        if node not in index:
            visit(node)
    return [cycle_in(edges, component) for component in components]


def cycle_in(edges: dict[str, set[str]], component: set[str]) -> list[str]:
    """A cycle through the smallest module of a strongly connected component, by breadth first."""
    start = min(component)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for target in sorted(edges[node] & component):
                if target == start:
                    return paths[node] + [start]
                if target not in paths:
                    paths[target] = paths[node] + [target]
                    following.append(target)
        frontier = following
    raise AssertionError(f'not strongly connected: {component}')


def test_the_package_has_no_import_cycle():
    found = cycles(package_edges(import_graph()))
    assert not found, 'import cycles:\n' + '\n'.join(' -> '.join(c) for c in found)


def test_core_imports_only_numpy_scipy_stdlib_and_core():
    graph = import_graph()
    bad = []
    for name, targets in sorted(graph.items()):
        if not name.startswith('formation_ros.core'):
            continue
        for target in sorted(targets):
            top = target.split('.')[0]
            if target.startswith('formation_ros.core') or target == 'formation_ros':
                continue
            if top == 'formation_ros' or not (top in CORE_ALLOWED
                                              or top in sys.stdlib_module_names):
                bad.append(f'{name} imports {target}')
    assert not bad, '\n'.join(bad)


def test_the_checks_see_a_cycle_and_every_kind_of_import():
    source = ('import formation_ros.b\n'
              'def f():\n    from formation_ros import c\n'
              'if TYPE_CHECKING:\n    from . import d\n')
    graph = {'formation_ros.a': imported(ast.parse(source), 'formation_ros.a', False)}
    graph.update({'formation_ros.b': set(), 'formation_ros.c': {'formation_ros.a'},
                  'formation_ros.d': set()})
    edges = package_edges(graph)
    assert edges['formation_ros.a'] == {'formation_ros.b', 'formation_ros.c', 'formation_ros.d'}
    assert cycles(edges) == [['formation_ros.a', 'formation_ros.c', 'formation_ros.a']]
