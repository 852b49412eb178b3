"""The import graph of formation_ros, read with ast, drawn by layer into docs/architecture.md.

`python3 scripts/import_layers.py` rewrites docs/architecture.md from the package's sources;
`--check` only says whether it is current (exit 1 if not). Standard library only, imports nothing
of the package. test/test_layers.py checks the graph: no import points up a layer, no cycle, and
the page is what this script writes now.
"""

import argparse
import ast
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
import sys
import textwrap

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / 'formation_ros'
ROOT = 'formation_ros'
DOC = REPO / 'docs' / 'architecture.md'
COMMAND = 'python3 scripts/import_layers.py'
_WIDTH = 99


@dataclass(frozen=True)
class Layer:
    """A layer of the package: the modules under `prefixes`, and what they are for."""

    name: str
    prefixes: tuple[str, ...]  # module names relative to formation_ros
    purpose: str


# Bottom to top: a module may import its own layer and the ones before it, never one after.
LAYERS = (
    Layer('core', ('core',), 'The thesis in numpy: models, control laws, geometry, '
          'obstacles and metrics; no ROS, no file formats.'),
    Layer('scenario', ('scenario', 'resources'), 'The YAML model of a team, the robot presets '
          'and the range of every node parameter, below everything that starts, reads or '
          'records a run, and where the installed files (config/) are; no ROS.'),
    Layer('interfaces', ('conversions', 'wire', 'visual', 'drawing', 'topics', 'params',
                         'bag', 'entry'),
          'Where the core meets ROS: messages and their CDR bytes (visual: those of the 3D '
          "scene; drawing: the recorder's TF and scene made of them), the table of topics, node "
          "parameters, bags, and the console scripts' first code (entry, which names the node "
          'and orchestrator modules it runs as strings, imported once its signal handlers are '
          'in place).'),
    Layer('nodes', ('nodes',), 'The ROS 2 nodes and what they share at run time (barrier, QoS '
          'profiles, executor, in-process delivery).'),
    Layer('report', ('report',), '`formation report`: metrics, figures and a page from a bag, '
          'and the Foxglove layout of a team; no rclpy.'),
    Layer('orchestrator', ('orchestrator',), '`formation`: the command line, the node graph of a '
          'scenario, its processes, network namespaces and the run; the benchmark.'),
)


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


@lru_cache(maxsize=1)
def sources() -> dict[str, tuple[Path, ast.Module]]:
    """Module name -> source file and its syntax tree, for every module of the package."""
    return {module_name(path): (path, ast.parse(path.read_text(encoding='utf-8'), str(path)))
            for path in sorted(PACKAGE.rglob('*.py'))}


def import_graph() -> dict[str, set[str]]:
    """Module -> every name its imports name (modules, and module.name for `from` imports)."""
    return {name: imported(tree, name, path.name == '__init__.py')
            for name, (path, tree) in sources().items()}


def packages() -> set[str]:
    """The package and every subpackage: the modules of an __init__.py file."""
    return {name for name, (path, _) in sources().items() if path.name == '__init__.py'}


def package_edges(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The graph restricted to the package's own modules (`from a import b`: a.b if a module).

    Imports of a package's __init__ (a docstring, which imports nothing: test_layers checks it)
    are left out: `from formation_ros.nodes import intra` is an import of nodes.intra.
    """
    skipped = packages()
    return {name: {target for target in targets
                   if target in graph and target != name and target not in skipped}
            for name, targets in graph.items() if name != ROOT}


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


def short(name: str) -> str:
    """'core.geometry' for formation_ros.core.geometry."""
    return name.removeprefix(f'{ROOT}.')


def layer_of(name: str) -> int | None:
    """The index in LAYERS of a module's layer; None for a module of no layer."""
    relative = short(name)
    for index, layer in enumerate(LAYERS):
        if any(relative == prefix or relative.startswith(f'{prefix}.')
               for prefix in layer.prefixes):
            return index
    return None


def upward_imports(edges: dict[str, set[str]]) -> list[str]:
    """Every import of a module from a layer above its own, and every module of no layer."""
    found = [f'{short(name)}: in no layer of scripts/import_layers.py LAYERS'
             for name in sorted(edges) if layer_of(name) is None]
    for name, targets in sorted(edges.items()):
        for target in sorted(targets):
            low, high = layer_of(name), layer_of(target)
            if low is not None and high is not None and high > low:
                found.append(f'{short(name)} ({LAYERS[low].name}) imports {short(target)} '
                             f'({LAYERS[high].name})')
    return found


def purpose(name: str) -> str:
    """The first line of a module's docstring ('' without one)."""
    docstring = ast.get_docstring(sources()[name][1])
    return docstring.splitlines()[0] if docstring else ''


def layer_members(edges: dict[str, set[str]]) -> list[list[str]]:
    """The modules of each layer of LAYERS, sorted."""
    return [sorted(name for name in edges if layer_of(name) == index)
            for index in range(len(LAYERS))]


def layer_arrows(edges: dict[str, set[str]]) -> dict[tuple[int, int], int]:
    """(importing layer, imported layer) -> the number of such module imports, between layers."""
    arrows: dict[tuple[int, int], int] = {}
    for name, targets in edges.items():
        for target in targets:
            pair = (layer_of(name), layer_of(target))
            if None not in pair and pair[0] != pair[1]:
                arrows[pair] = arrows.get(pair, 0) + 1
    return arrows


def drawn_name(name: str, layer: Layer) -> str:
    """A module as the drawing names it: without its layer's package ('geometry' in core)."""
    relative = short(name)
    return relative.removeprefix(f'{layer.name}.') if layer.prefixes == (layer.name,) else relative


def drawing(edges: dict[str, set[str]]) -> list[str]:
    """The layers top to bottom with their modules, and under each the layers it imports."""
    members = layer_members(edges)
    arrows = layer_arrows(edges)
    skipped = packages()
    width = max(len(layer.name) for layer in LAYERS) + 3
    lines = []
    for index in reversed(range(len(LAYERS))):
        names = ' '.join(drawn_name(name, LAYERS[index]) for name in members[index]
                         if name not in skipped)
        wrapped = textwrap.wrap(names, _WIDTH - width) or ['']
        lines.append(f'{LAYERS[index].name:<{width}}{wrapped[0]}')
        lines += [f'{"│":<{width}}{line}' for line in wrapped[1:]]
        below = [f'{LAYERS[target].name} ({arrows[(index, target)]})'
                 for target in reversed(range(index)) if (index, target) in arrows]
        if below:
            lines.append(f'{"│":<{width}}↓ imports ' + ', '.join(below))
            lines.append('│')
    return lines


def mermaid(edges: dict[str, set[str]]) -> list[str]:
    """The layer graph as a Mermaid flowchart (an arrow: the layer imports the one below)."""
    arrows = layer_arrows(edges)
    return ['flowchart TD'] + [f'  {LAYERS[low].name} -->|{count}| {LAYERS[high].name}'
                               for (low, high), count in sorted(arrows.items(), reverse=True)]


def module_table(edges: dict[str, set[str]], index: int) -> list[str]:
    """One row per module of a layer: its purpose and the package modules it imports."""
    rows = ['| module | what it is | imports (of this package) |', '|---|---|---|']
    for name in layer_members(edges)[index]:
        imports = ', '.join(f'`{short(target)}`' for target in sorted(edges[name])) or '—'
        text = purpose(name).replace('|', '\\|')
        rows.append(f'| `{short(name)}` | {text} | {imports} |')
    return rows


def render() -> str:
    """docs/architecture.md as the package's imports make it now."""
    edges = package_edges(import_graph())
    lines = [
        '# Architecture: the layers and their imports',
        '',
        f'<!-- Written by `{COMMAND}` from the imports of formation_ros/: do not edit. -->',
        '',
        'The package is six layers. A module imports modules of its own layer and of the layers',
        'below it, never of one above, and no import cycle exists: `test/test_layers.py` fails',
        'otherwise, and when this page is not what the script writes from the sources now. The',
        'graph counts every import statement, also those inside functions. Regenerate the page',
        'with:',
        '',
        '```sh',
        COMMAND,
        '```',
        '',
        '## The layers, top to bottom',
        '',
        'Each layer with its modules; under it, the layers its modules import and how many',
        'module imports point there.',
        '',
        '```text',
        *drawing(edges),
        '```',
        '',
        'The same arrows between layers, drawn (GitHub renders this block):',
        '',
        '```mermaid',
        *mermaid(edges),
        '```',
        '',
    ]
    for index in reversed(range(len(LAYERS))):
        lines += [f'## {LAYERS[index].name}', '', *textwrap.wrap(LAYERS[index].purpose, _WIDTH),
                  '', *module_table(edges, index), '']
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--check', action='store_true',
                        help=f'exit 1 if {DOC.relative_to(REPO)} is not current; write nothing')
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = DOC.is_file() and DOC.read_text(encoding='utf-8') == text
        print(f'{DOC.relative_to(REPO)}: {"current" if current else f"stale: run {COMMAND}"}')
        return 0 if current else 1
    DOC.write_text(text, encoding='utf-8')
    print(f'wrote {DOC.relative_to(REPO)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
