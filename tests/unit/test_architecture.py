"""The layout docs/architecture.md describes, checked from the sources: which package may
import which, no private names across modules, and every third-party module a package
imports named in its package.xml (so rosdep installs it on a native Jazzy machine)."""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src"

# docs/architecture.md, "Who may import whom": a package imports only those below it.
MAY_IMPORT = {
    "ballplate_common": set(),
    "ballplate_control": {"ballplate_common"},
    "ballplate_sim": {"ballplate_common"},
    "ballplate_driver": {"ballplate_common"},
    "ballplate_studies": {"ballplate_common", "ballplate_control", "ballplate_sim"},
    "ballplate_bag": {"ballplate_common", "ballplate_studies"},
    "ballplate_live": {"ballplate_common", "ballplate_bag"},
    "ballplate_bringup": {"ballplate_common", "ballplate_control", "ballplate_sim",
                          "ballplate_driver", "ballplate_studies", "ballplate_bag"},
}
ROS_FREE = ("ballplate_studies",)  # nothing in it may import ROS, not even lazily
ROS_ROOTS = {"rclpy", "launch", "launch_ros", "rcl_interfaces", "ament_index_python",
             "rosidl_runtime_py", "builtin_interfaces"}
# Import name → rosdep key, for what is neither the standard library, ROS nor ours.
THIRD_PARTY = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
               "serial": "python3-serial", "matplotlib": "python3-matplotlib",
               "zstandard": "python3-zstandard", "lz4": "python3-lz4"}
# Import name → why rosdep cannot install it: pip only, pinned in requirements.txt
# (`make setup` installs it on both installs).
PIP_ONLY = {"numba": "rosdep's python3-numba has no Ubuntu noble (Jazzy) entry",
            "cma": "rosdep has no key for it",
            "dask": "the client and every worker need the one pinned version",
            "foxglove": "rosdep has no key for foxglove-sdk"}
PIP_NAMES = {"foxglove": "foxglove-sdk"}  # where the distribution's name is not the import's


def _sources(package: str) -> list[Path]:
    root = SRC / package
    return sorted([*(root / package).glob("*.py"), *(root / "launch").glob("*.py")])


def _imports(path: Path) -> list[tuple[int, str, list[str]]]:
    """(line, module, names) of every import in the file, at any depth."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.append((node.lineno, node.module, [a.name for a in node.names]))
    return out


def _is_ros(root: str) -> bool:
    return root in ROS_ROOTS or root.endswith(("_msgs", "_srvs"))


def _declared(package: str) -> set[str]:
    tree = ET.parse(SRC / package / "package.xml")
    return {e.text.strip() for tag in ("depend", "exec_depend")
            for e in tree.getroot().iter(tag)}


def test_every_package_under_src_is_in_the_rules():
    assert {p.name for p in SRC.iterdir() if (p / "package.xml").exists()} == set(MAY_IMPORT)


@pytest.mark.parametrize("package", sorted(MAY_IMPORT))
def test_a_package_imports_only_the_packages_below_it(package):
    wrong = []
    for path in _sources(package):
        for line, module, _ in _imports(path):
            root = module.split(".")[0]
            if root.startswith("ballplate_") and root != package \
                    and root not in MAY_IMPORT[package]:
                wrong.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("package", ROS_FREE)
def test_the_studies_never_import_ros(package):
    found = [f"{p.relative_to(ROOT)}:{line} imports {module}" for p in _sources(package)
             for line, module, _ in _imports(p) if _is_ros(module.split(".")[0])]
    assert not found, "\n".join(found)


def test_no_module_imports_a_private_name_from_another():
    found = []
    for path in [*SRC.glob("*/*/*.py"), *(ROOT / "bench").glob("*.py")]:
        for line, module, names in _imports(path):
            if module.split(".")[0].startswith("ballplate_") or module in {
                    p.stem for p in (ROOT / "bench").glob("*.py")}:
                found += [f"{path.relative_to(ROOT)}:{line} {module}.{n}" for n in names
                          if n.startswith("_") and not n.startswith("__")]
    assert not found, "\n".join(found)


MAX_FUNCTION_LINES = 60  # STYLE: a function a reader can hold


def test_no_function_in_src_is_longer_than_a_reader_can_hold():
    long = []
    for path in SRC.glob("*/*/*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {lines}")
    assert not long, "\n".join(long)


@pytest.mark.parametrize("package", sorted(MAY_IMPORT))
def test_package_xml_names_every_module_the_code_imports(package):
    declared, missing = _declared(package), []
    for path in _sources(package):
        for line, module, _ in _imports(path):
            root = module.split(".")[0]
            if root in sys.stdlib_module_names or root == package or root == "__future__":
                continue
            if root.startswith("ballplate_") or _is_ros(root):
                key = root
            elif root in THIRD_PARTY:
                key = THIRD_PARTY[root]
            elif root in PIP_ONLY:
                assert any(req.split("==")[0] == PIP_NAMES.get(root, root) for req in
                           (ROOT / "requirements.txt").read_text().splitlines()), root
                continue
            else:
                pytest.fail(f"{path.relative_to(ROOT)}:{line} imports {root}: give it its "
                            "rosdep key in THIRD_PARTY and its package.xml")
            if key not in declared:
                missing.append(f"{path.relative_to(ROOT)}:{line} imports {root}: "
                               f"<exec_depend>{key}</exec_depend> is missing")
    assert not missing, "\n".join(missing)
