"""tools/mutation.py: which modules mutmut mutates, and how argued mutants are counted."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
import mutation  # noqa: E402

sys.path.pop(0)


def test_every_pure_module_is_mutated_and_no_node_module_is():
    modules = mutation.pure_modules()
    assert "src/ballplate_studies/metrics.py" in modules
    assert "src/ballplate_common/protocol.py" in modules
    for node in ("src/ballplate_control/controller_node.py", "src/ballplate_sim/plant_node.py",
                 "src/ballplate_common/node_common.py", "src/ballplate_bag/bag_record.py"):
        assert node not in modules
    assert not any(m.endswith("__init__.py") for m in modules)


def test_a_module_importing_ros_even_inside_a_function_is_not_pure(tmp_path):
    lazy = tmp_path / "lazy.py"
    lazy.write_text("def main():\n    from sensor_msgs.msg import JointState\n")
    plain = tmp_path / "plain.py"
    plain.write_text("import numpy as np\nfrom . import sibling\n")
    assert not mutation.is_pure(lazy) and mutation.is_pure(plain)


def test_argued_mutants_are_counted_apart_and_patterns_match_whole_names():
    status = {"p.m.x_f__mutmut_1": "survived", "p.m.x_f__mutmut_2": "killed",
              "p.m.x_main__mutmut_1": "no tests", "p.m.x_main__mutmut_2": "no tests",
              "p.m.x_g__mutmut_1": "survived"}
    claims = {"equivalent": {"p.m.x_f__mutmut_1": "why"},
              "out_of_reach": {"p.m.x_main__mutmut_*": "a process"}}
    final = mutation.classify(status, claims)
    assert final == {"p.m.x_f__mutmut_1": "equivalent", "p.m.x_f__mutmut_2": "killed",
                     "p.m.x_main__mutmut_1": "out_of_reach",
                     "p.m.x_main__mutmut_2": "out_of_reach", "p.m.x_g__mutmut_1": "survived"}
    assert mutation.live_mutants(status, claims) == ["p.m.x_g__mutmut_1"]
    # A claim does not turn a killed mutant into an argued one.
    assert mutation.classify({"p.m.x_f__mutmut_1": "killed"}, claims) == {
        "p.m.x_f__mutmut_1": "killed"}


def test_the_argued_files_load_and_name_mutants_of_pure_modules():
    claims = mutation.argued()
    modules = {Path(m).stem for m in mutation.pure_modules()}
    names = [n for kind in mutation.ARGUED_KINDS for n in claims[kind]]
    assert names, "tools/mutation_equivalent/ argues no mutant"
    for name in names:
        package, module, rest = name.split(".", 2)
        assert package in mutation.PACKAGES and module in modules, name
        assert "__mutmut_" in rest, name
    for kind in mutation.ARGUED_KINDS:
        assert all(reason.strip() for reason in claims[kind].values()), kind


def test_a_file_with_an_unknown_section_is_refused(tmp_path, monkeypatch):
    (tmp_path / "x.yaml").write_text("equivalents:\n  a.b.x_c__mutmut_1: typo\n")
    monkeypatch.setattr(mutation, "EQUIVALENT", tmp_path)
    monkeypatch.setattr(mutation, "ROOT", tmp_path)
    with pytest.raises(SystemExit, match="unknown sections"):
        mutation.argued()


def test_every_hand_written_mutant_still_applies_and_names_tests_that_exist():
    """tools/mutate.py replaces an exact text: after a refactor of its line, a mutant
    would stop the whole run ("not found once") instead of testing anything."""
    import ast

    sys.path.insert(0, str(ROOT / "tools"))
    import mutate

    sys.path.pop(0)
    for what, rel, original, mutated, tests in mutate.MUTANTS:
        text = (ROOT / rel).read_text()
        assert text.count(original) == 1, f"{what}: its text is in {rel} {text.count(original)}×"
        ast.parse(text.replace(original, mutated))  # still Python, so the tests can fail
        for test in tests:
            path, _, name = test.partition("::")
            source = (ROOT / path).read_text()
            assert not name or f"def {name.split('[')[0]}(" in source, f"{what}: no {test}"
