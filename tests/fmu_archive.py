"""Reading a built FMU archive in the tests: its model description and the
imports of the Python it ships (parsed, so docstrings do not count)."""

import ast
import zipfile
from xml.etree import ElementTree


def model_description(fmu_path):
    """``(root element of modelDescription.xml, list of archive entry names)``."""
    with zipfile.ZipFile(fmu_path) as z:
        return ElementTree.fromstring(z.read("modelDescription.xml")), z.namelist()


def shipped_imports(fmu_path):
    """``{module name: set of top-level packages it imports}`` for every
    Python module directly in the FMU's ``resources/``."""
    found = {}
    with zipfile.ZipFile(fmu_path) as z:
        for name in z.namelist():
            if not (name.startswith("resources/") and name.count("/") == 1
                    and name.endswith(".py")):
                continue
            roots = set()
            for node in ast.walk(ast.parse(z.read(name).decode())):
                if isinstance(node, ast.Import):
                    roots |= {a.name.split(".")[0] for a in node.names}
                elif isinstance(node, ast.ImportFrom):
                    roots.add((node.module or "").split(".")[0])
            found[name[len("resources/"):-3]] = roots
    return found
