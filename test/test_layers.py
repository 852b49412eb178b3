"""The package's import graph (scripts/import_layers.py): no import up a layer, no cycle.

Also: the core imports only numpy and the standard library, and docs/architecture.md is what
the script writes from the sources now.
"""

import ast
import importlib.util
from pathlib import Path
import subprocess
import sys

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / 'scripts' / 'import_layers.py'
CORE_ALLOWED = {'numpy'}


def load_script():
    """scripts/import_layers.py as a module (it is not part of the package)."""
    spec = importlib.util.spec_from_file_location('import_layers', SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


layers = load_script()


def test_no_import_points_up_a_layer() -> None:
    edges = layers.package_edges(layers.import_graph())
    assert len(edges) > 40  # the whole package was read
    found = layers.upward_imports(edges)
    assert not found, 'imports that point up:\n' + '\n'.join(found)


def test_the_package_has_no_import_cycle() -> None:
    found = layers.cycles(layers.package_edges(layers.import_graph()))
    assert not found, 'import cycles:\n' + '\n'.join(' -> '.join(c) for c in found)


def test_every_package_init_imports_nothing() -> None:
    # the graph leaves imports of a package's __init__ out: they must hide nothing
    graph = layers.import_graph()
    found = {name: graph[name] for name in layers.packages() if graph[name]}
    assert not found


def test_core_imports_only_numpy_stdlib_and_core() -> None:
    bad = []
    for name, targets in sorted(layers.import_graph().items()):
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


def test_the_checks_see_a_cycle_an_up_import_and_every_kind_of_import() -> None:
    source = ('import formation_ros.core.b\n'
              'def f():\n    from formation_ros.core import c\n'
              'if TYPE_CHECKING:\n    from . import d\n'
              'from formation_ros.nodes import plant\n')
    name = 'formation_ros.core.a'
    graph = {name: layers.imported(ast.parse(source), name, False)}
    graph.update({'formation_ros.core.b': set(), 'formation_ros.core.c': {name},
                  'formation_ros.core.d': set(), 'formation_ros.nodes.plant': set(),
                  'formation_ros.core': set(), 'formation_ros.nodes': set(), 'spare': set()})
    edges = {module: {target for target in targets if target in graph and target != module}
             for module, targets in graph.items()}
    assert edges[name] == {'formation_ros.core.b', 'formation_ros.core.c',
                           'formation_ros.core.d', 'formation_ros.core',
                           'formation_ros.nodes', 'formation_ros.nodes.plant'}
    assert layers.cycles(edges) == [[name, 'formation_ros.core.c', name]]
    found = layers.upward_imports(edges)
    assert 'core.a (core) imports nodes.plant (nodes)' in found
    assert 'spare: in no layer of scripts/import_layers.py LAYERS' in found


def test_docs_architecture_is_what_the_script_writes_now() -> None:
    assert layers.DOC.read_text(encoding='utf-8') == layers.render(), (
        f'docs/architecture.md is stale: run {layers.COMMAND}')
    check = subprocess.run([sys.executable, str(SCRIPT), '--check'], capture_output=True,
                           text=True, timeout=60)
    assert check.returncode == 0, check.stdout + check.stderr
    assert check.stdout == 'docs/architecture.md: current\n'
