"""The package's top-level names."""

import numpy as np

import tprl
from tprl import surfaces


def test_top_level_names_resolve():
    for name in tprl.__all__:
        assert getattr(tprl, name) is not None


def test_one_call_geodesics_from_the_top():
    V, F = surfaces.flat_disk(1.0, n_vertices=300)
    D = tprl.geodesic_distances(V, F, [0, 1], method="dijkstra")
    assert D.shape == (2, len(V)) and D[0, 0] == 0 and D[1, 1] == 0
    assert np.all(D[0] >= np.linalg.norm(V - V[0], axis=1) - 1e-12)


def _package_imports():
    """(module path, imported module, imported names) of every relative or ``tprl`` import in the package."""
    import ast
    from pathlib import Path

    root = Path(tprl.__file__).parent
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        package = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
        here = ".".join(parts if parts[-1] != "__init__" else parts[:-1])
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package[:len(package) - node.level + 1]
                    target = ".".join(base + ((node.module,) if node.module else ()))
                elif node.module and node.module.split(".")[0] == "tprl":
                    target = node.module
                else:
                    continue
                yield here, target, [a.name for a in node.names]
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] == "tprl":
                        yield here, a.name, []


def test_the_library_never_imports_the_command_line():
    offenders = [(here, target) for here, target, names in _package_imports()
                 if not here.startswith("tprl.cli") and
                 (target.startswith("tprl.cli") or (target == "tprl" and "cli" in names))]
    assert offenders == []


def test_no_private_name_is_imported_from_another_module():
    # a private module (tprl/io/_reading.py) serves its own package only; a private name, its own module
    offenders = []
    for here, target, names in _package_imports():
        parent = target.rsplit(".", 1)[0]
        private_module = any(part.startswith("_") for part in target.split(".")) and not here.startswith(parent)
        private_names = [n for n in names if n.startswith("_") and n != "__version__"]
        if target != here and (private_names or private_module):
            offenders.append((here, target, private_names))
    assert offenders == []
