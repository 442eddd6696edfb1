"""The layers of ``nrm/`` and their imports, read from the source with ast.

Each module belongs to a layer; a module imports only modules of its own
layer or of a lower one (every import counts, also one inside a function),
the imports between modules form no cycle, and no module imports another
module's private name (one with a leading underscore). The layers, from
the bottom:

0. ``nrm.limits``: the table of allowed values;
1. ``nrm.subject``: a subject's parameters with Table 2;
2. ``nrm.fmi`` (sessions, build, cache) and ``nrm.formulas`` (the paper's
   closed forms), side by side: neither imports the other;
3. ``nrm.experiments``: experiments on the FMUs, with the formulas;
4. ``nrm.prediction``: one subject's N-RM by both methods;
5. ``nrm.frontends``: the command line, batches, reports, figures.

``nrm/__init__.py`` is the public API above all of them: it imports its
names lazily (PEP 562), so a module below may still read
``nrm.__version__``.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "nrm"

#: Layer of each top-level module or subpackage of nrm.
LAYERS = {"limits": 0, "subject": 1, "fmi": 2, "formulas": 2, "experiments": 3,
          "prediction": 4, "frontends": 5}

#: Private names a module still imports from another, each with the reason;
#: to be removed as the importing module is changed.
PENDING_PRIVATE = set()


def module_name(path, root=ROOT):
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(root=ROOT):
    """``{module: [(imported module, name or None, line)]}`` of every nrm
    module under ``root`` (relative imports resolved)."""
    modules = {module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    found = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        out = found.setdefault(name, [])
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                out.extend((a.name, None, node.lineno) for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                for a in node.names:
                    target = f"{base}.{a.name}"
                    if target in modules:         # from package import module
                        out.append((target, None, node.lineno))
                    else:
                        out.append((base, a.name, node.lineno))
    return {m: [i for i in out if i[0] == "nrm" or i[0].startswith("nrm.")]
            for m, out in found.items()}


def layer(module):
    parts = module.split(".")
    if len(parts) < 2:
        return None                       # the package itself: the lazy API
    return LAYERS[parts[1]]


def upward_imports(found):
    bad = []
    for module, targets in found.items():
        here = layer(module)
        if here is None:
            continue
        for target, name, line in targets:
            there = layer(target)
            if there is None:
                if name not in (None, "__version__"):
                    bad.append(f"{module}:{line} imports {name} from nrm (the API above "
                               "every layer); import it from its module")
                continue
            same_part = target.split(".")[1] == module.split(".")[1]
            if there > here or (there == here and not same_part):
                bad.append(f"{module}:{line} imports {target} (layer {there}) from layer "
                           f"{here}")
    return bad


def cycles(found):
    """The strongly connected sets of more than one module (Tarjan)."""
    graph = {m: {t for t, _, _ in targets if t in found and t != m}
             for m, targets in found.items()}
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def private_imports(found):
    return [f"{module}:{line} imports the private {name} of {target}"
            for module, targets in found.items() for target, name, line in targets
            if name is not None and name.startswith("_") and not name.startswith("__")
            and (module, target, name) not in PENDING_PRIVATE]


def test_every_module_has_a_layer():
    unknown = sorted({m.split(".")[1] for m in imports() if "." in m} - set(LAYERS))
    assert not unknown, f"modules outside the layer map: {unknown}"


def test_every_layer_imports_only_downward():
    assert upward_imports(imports()) == []


def test_no_import_cycle():
    assert cycles(imports()) == []


def test_no_private_name_is_imported_across_modules():
    assert private_imports(imports()) == []


def test_the_package_imports_its_api_lazily():
    """``nrm/__init__.py`` imports no submodule as it is imported."""
    tree = ast.parse((ROOT / "__init__.py").read_text(encoding="utf-8"))
    eager = [n.lineno for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))
             and any((getattr(n, "module", None) or a.name).startswith("nrm")
                     for a in n.names)]
    assert eager == []


@pytest.mark.parametrize("source, rule", [
    ("from nrm.frontends.cli import main\n", upward_imports),
    ("from nrm.experiments.ssp import read_package\n", upward_imports),
    ("from nrm.formulas.analytic import _log_K\n", private_imports),
])
def test_the_rules_catch_a_bad_import(tmp_path, source, rule):
    """The checks fail on a copy of nrm/ with one bad import added to
    nrm/formulas/relation.py (an upward import, a private name) and on an
    added cycle."""
    import shutil
    copy = tmp_path / "nrm"
    shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns("__pycache__"))
    target = copy / "formulas" / "relation.py"
    target.write_text(target.read_text(encoding="utf-8") + "\n\ndef _probe():\n    "
                      + source.replace("\n", "\n    "), encoding="utf-8")
    assert rule(imports(copy))


def test_the_cycle_check_catches_a_cycle(tmp_path):
    import shutil
    copy = tmp_path / "nrm"
    shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns("__pycache__"))
    target = copy / "frontends" / "errors.py"
    target.write_text(target.read_text(encoding="utf-8")
                      + "\n\ndef _probe():\n    from nrm.frontends.cli import main\n",
                      encoding="utf-8")
    assert cycles(imports(copy))
