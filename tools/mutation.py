"""Mutation testing of the pure modules with mutmut: `make mutation`, then `make mutation-report`.

mutmut (pinned in requirements-mutation.txt) rewrites every function of a module into many
one-change mutants and runs, for each, the unit tests that reach that function. It
expects each importable package directly under ``src/``; here a package lives one
level deeper (``src/<pkg>/<pkg>/``, as colcon wants it). So this script keeps a
staging folder, ``build/mutation/``, whose ``src/<pkg>`` are links to the real
packages, and runs mutmut there. The staging folder, with mutmut's ``mutants/`` and
its results, persists: a second run resumes where the first stopped and retests the
functions that changed since (``--retest`` for the live mutants after new tests).

    python tools/mutation.py run                       # every pure module
    python tools/mutation.py run --module metrics      # modules whose name matches
    python tools/mutation.py run --retest              # the live mutants, after new tests
    python tools/mutation.py run --unchecked --module law  # law's mutants no run reached
    python tools/mutation.py run --fresh --module cdr  # forget cdr's results, test anew
    python tools/mutation.py report                    # the score, per package
    python tools/mutation.py report --survivors        # and every live mutant
    python tools/mutation.py show NAME                 # one mutant's diff

Pure means: no import of ROS anywhere in the module (the node modules need
processes; their mutants stay in tools/mutate.py with the integration tests).
``tools/mutation_equivalent/*.yaml`` list the live mutants that cannot change
behaviour (``equivalent``) or that the unit tests cannot run (``out_of_reach``), each
with its reason; the report counts them apart. docs/testing.md
holds the scores.
"""

from __future__ import annotations

import argparse
import ast
import fnmatch
import os
import re
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
STAGE = ROOT / "build" / "mutation"
EQUIVALENT = ROOT / "tools" / "mutation_equivalent"  # <module>.yaml: name → reason
PACKAGES = ("ballplate_common", "ballplate_control", "ballplate_sim", "ballplate_driver",
            "ballplate_studies", "ballplate_bag", "ballplate_live", "ballplate_bringup")
# Import roots that make a module a ROS adapter rather than a pure module.
ROS_ROOTS = {"rclpy", "launch", "launch_ros", "rcl_interfaces", "ament_index_python",
             "rosidl_runtime_py", "builtin_interfaces"}
# Folders the unit tests read beside the sources (vectors, configs, bench scripts).
DATA = ("config", "bench", "docs")
# Unit tests that look at the repository's layout or run `make`, not at a module:
# in the staging folder they cannot pass, and they test no pure function.
NOT_IN_STAGE = ("tests/unit/test_bench_quick.py", "tests/unit/test_pure_modules.py")
DESELECT = ("launch",)  # test_rigs.py's tests of the launch files (-k)
# The wording of messages: "XXtextXX" and case swaps. What a user reads is checked
# where it matters (exit-2 one-liners, the docs' tables) by the integration tests;
# a unit test per sentence would pin prose, not behaviour. Keys and names that the
# code looks up fail loudly on their own (KeyError, a missing file).
DISABLED_TYPES = ("string.wrap", "string.lower", "string.upper", "string.method.swap")
LIVE = ("survived", "no tests")
ARGUED_KINDS = ("equivalent", "out_of_reach")
TRAMPOLINE_MARK = "__mutmut_"  # in every function mutmut has rewritten
STATUS_RE = re.compile(r"^\s*(\S+): (.+)$")


def is_pure(path: Path) -> bool:
    """True when nothing in the module imports ROS (a node or launch file does)."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            roots = {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            roots = {node.module.split(".")[0]}
        else:
            continue
        if any(r in ROS_ROOTS or r.endswith(("_msgs", "_srvs")) for r in roots):
            return False
    return True


def is_compiled(path: Path) -> bool:
    """True for a module numba compiles: numba cannot compile mutmut's trampolines, so
    its mutants are hand-written (tools/mutate.py) instead."""
    return any(isinstance(node, ast.ImportFrom) and node.module == "numba"
               for node in ast.walk(ast.parse(path.read_text())))


def pure_modules() -> list[str]:
    """The pure modules as mutmut sees them in the staging folder: src/<pkg>/<mod>.py."""
    out = []
    for pkg in PACKAGES:
        for f in sorted((ROOT / "src" / pkg / pkg).glob("*.py")):
            if f.name != "__init__.py" and is_pure(f) and not is_compiled(f):
                out.append(f"src/{pkg}/{f.name}")
    return out


def _link(at: Path, to: Path) -> None:
    if at.is_symlink() and at.resolve() == to.resolve():
        return
    if at.is_symlink() or at.exists():
        at.unlink()
    at.parent.mkdir(parents=True, exist_ok=True)
    at.symlink_to(os.path.relpath(to, at.parent))


def _toml_list(items) -> str:
    return "[" + ", ".join(f'"{i}"' for i in items) + "]"


def stage(modules: list[str]) -> None:
    """Links to the packages, tests and data, and mutmut's configuration."""
    for pkg in PACKAGES:
        _link(STAGE / "src" / pkg, ROOT / "src" / pkg / pkg)
    for name in ("tests", *DATA):
        _link(STAGE / name, ROOT / name)
    ignores = [f"--ignore={t}" for t in NOT_IN_STAGE]
    deselect = ["-k", " and ".join(f"not {k}" for k in DESELECT)]
    (STAGE / "pyproject.toml").write_text(
        "# Written by tools/mutation.py on every run: edit it there.\n"
        "[tool.pytest.ini_options]\n"
        'markers = ["integration: starts real node processes over DDS"]\n'
        "[tool.mutmut]\n"
        f"source_paths = {_toml_list(f'src/{p}' for p in PACKAGES)}\n"
        f"only_mutate = {_toml_list(modules)}\n"
        f"pytest_add_cli_args = {_toml_list(['-p', 'no:cacheprovider', '-p', 'no:randomly'])}\n"
        f"pytest_add_cli_args_test_selection = {_toml_list(['tests/unit', *ignores, *deselect])}\n"
        f"also_copy = {_toml_list(DATA)}\n"
        f"disable_mutation_types = {_toml_list(DISABLED_TYPES)}\n")


def forget_results(modules: list[str]) -> None:
    """Start ``modules`` afresh: their mutants are made and tested again."""
    for module in modules:
        copy = STAGE / "mutants" / module
        copy.unlink(missing_ok=True)
        copy.with_name(copy.name + ".meta").unlink(missing_ok=True)


def restore_mutated_copies(modules: list[str]) -> None:
    """Remove the copies in mutants/ that hold no mutants, so that mutmut makes them
    again. mutmut takes a copy newer than its source as mutated; a plain copy (a
    module not yet mutated, or one overwritten while mutmut was told to leave it out)
    would never be mutated, and all its mutants would read "no tests". Results of
    unchanged functions are kept when mutmut makes a file again."""
    for module in modules:
        copy = STAGE / "mutants" / module
        if copy.exists() and TRAMPOLINE_MARK not in copy.read_text():
            copy.unlink()


def mutmut(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mutmut", *args], cwd=STAGE,
                          capture_output=True, text=True)


def run(names: list[str], jobs: int) -> int:
    """mutmut over every pure module; only the mutants ``names`` (fnmatch patterns)
    when given. mutmut is always configured with all of them: told to leave a module
    out, it overwrites that module's mutated copy with the plain source."""
    modules = pure_modules()
    stage(modules)
    restore_mutated_copies(modules)
    # mutmut's record of which tests reach which function: made anew on every run
    # (a minute or two, against the hours of a run), so that it always matches the
    # tests and the mutated copies as they are now.
    (STAGE / "mutants" / "mutmut-stats.json").unlink(missing_ok=True)
    chosen = f", {len(names)} mutant names or patterns" if names else ""
    print(f"mutation: {len(modules)} modules in {STAGE}{chosen}; mutmut prints its "
          "progress (killed 🎉, timeout ⏰, suspicious 🤔, survived 🙁, no tests 🫥)",
          flush=True)
    proc = subprocess.Popen([sys.executable, "-m", "mutmut", "run", "--max-children",
                             str(jobs), *names], cwd=STAGE, start_new_session=True)
    try:
        return proc.wait()
    except KeyboardInterrupt:
        # mutmut keeps what it finished; the next run resumes from there.
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait()
        print("\nmutation: stopped; `make mutation` resumes", file=sys.stderr)
        return 130


def results() -> dict[str, str]:
    """Every mutant's status, by name, from mutmut's own records: of every pure module,
    whatever subset the last run was limited to (mutmut lists only its configured ones)."""
    stage(pure_modules())
    proc = mutmut("results", "--all", "true")
    if proc.returncode:
        sys.exit(f"mutation: `mutmut results` failed (run `make mutation` first):\n"
                 f"{proc.stderr}")
    out = {}
    for line in proc.stdout.splitlines():
        m = STATUS_RE.match(line)
        if m:
            out[m.group(1)] = m.group(2).strip()
    return out


def argued() -> dict[str, dict[str, str]]:
    """The live mutants somebody argued about, per kind: ``equivalent`` (the mutant
    cannot change behaviour) and ``out_of_reach`` (the unit tests cannot run it:
    import-time code, a CLI's main or a serial port, which tests/integration runs as
    processes). Keys are mutant names or fnmatch patterns; values the one-line reason."""
    out: dict[str, dict[str, str]] = {kind: {} for kind in ARGUED_KINDS}
    for f in sorted(EQUIVALENT.glob("*.yaml")):
        data = yaml.safe_load(f.read_text()) or {}
        unknown = set(data) - set(ARGUED_KINDS)
        if unknown:
            sys.exit(f"mutation: {f.relative_to(ROOT)}: unknown sections {sorted(unknown)}")
        for kind in ARGUED_KINDS:
            out[kind].update({str(k): str(v) for k, v in (data.get(kind) or {}).items()})
    return out


def _kind_of(name: str, claims: dict[str, dict[str, str]]) -> str | None:
    for kind in ARGUED_KINDS:
        if any(fnmatch.fnmatchcase(name, pattern) for pattern in claims[kind]):
            return kind
    return None


def _package(name: str) -> str:
    return name.split(".")[0]


def _module_name(module: str) -> str:
    """src/ballplate_pkg/module.py → ballplate_pkg.module"""
    return ".".join(Path(module).with_suffix("").parts[1:])


def _module_file(name: str) -> str:
    """ballplate_pkg.module.x_func__mutmut_3 → src/ballplate_pkg/module.py"""
    pkg, module = name.split(".")[:2]
    return f"src/{pkg}/{module}.py"


def classify(status: dict[str, str], claims: dict[str, dict[str, str]]) -> dict[str, str]:
    """Each mutant's final status: mutmut's, or the argued kind for a live one."""
    out = {}
    for name, st in status.items():
        if st in LIVE:
            st = _kind_of(name, claims) or st
        out[name] = st
    return out


def live_mutants(status: dict[str, str], claims: dict[str, dict[str, str]]) -> list[str]:
    """Mutants the tests let through that nobody argued about."""
    return sorted(n for n, s in classify(status, claims).items() if s in LIVE)


def report(show_survivors: bool, by_module: bool = False) -> int:
    status, claims = results(), argued()
    final = classify(status, claims)
    table: dict[str, Counter] = {}
    for name, st in final.items():
        group = ".".join(name.split(".")[:2]) if by_module else _package(name)
        table.setdefault(group, Counter())[st] += 1
    cols = ("killed", "timeout", "survived", "no tests", *ARGUED_KINDS, "not checked")
    print(f"| {'module' if by_module else 'package'} | mutants | "
          f"{' | '.join(c.replace('_', ' ') for c in cols)} | other "
          "| score |")
    print("|---|---:|" + "---:|" * (len(cols) + 2))
    total = Counter()
    for pkg in sorted(table):
        total.update(table[pkg])
        print(_row(pkg, table[pkg], cols))
    print(_row("**all**", total, cols))
    live = live_mutants(status, claims)
    if show_survivors:
        for name in live:
            print(f"{final[name]:9s} {name}")
    stale = [p for kind in ARGUED_KINDS for p in claims[kind]
             if not any(fnmatch.fnmatchcase(n, p) for n in status)]
    for pattern in stale:
        print(f"mutation: {EQUIVALENT.name}/ names {pattern}, which matches no mutant",
              file=sys.stderr)
    return 1 if live or stale else 0


def _row(label: str, row: Counter, cols) -> str:
    n = sum(row.values())
    other = n - sum(row[c] for c in cols)
    # The score: the killed share of the mutants tested and not argued about (a
    # timeout counts as killed: the tests did not pass).
    killed = row["killed"] + row["timeout"]
    tested = killed + sum(row[c] for c in LIVE)
    pct = f"{100 * killed / tested:.1f} %" if tested else "–"
    return f"| {label} | {n} | " + " | ".join(str(row[c]) for c in cols) + \
        f" | {other} | {pct} |"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="mutate and test (resumes)")
    r.add_argument("--module", action="append", default=[],
                   help="only modules whose file name contains this (repeatable)")
    r.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    r.add_argument("--fresh", action="store_true",
                   help="forget the results of the chosen modules and test them all again")
    r.add_argument("--retest", action="store_true",
                   help="run the live mutants again (after adding tests): a run retests "
                        "changed functions, not mutants that older tests let through")
    r.add_argument("--unchecked", action="store_true",
                   help="only the mutants no run has reached yet, of the chosen modules "
                        "(mutmut, given names, tests them again even when killed)")
    rep = sub.add_parser("report", help="the score per package")
    rep.add_argument("--survivors", action="store_true", help="list the live mutants")
    rep.add_argument("--modules", action="store_true", help="a row per module")
    sh = sub.add_parser("show", help="one mutant's diff")
    sh.add_argument("name")
    args = ap.parse_args(argv)
    if args.command == "run":
        modules = [m for m in pure_modules()
                   if not args.module or any(k in Path(m).name for k in args.module)]
        if not modules:
            ap.error(f"no pure module matches {args.module}")
        if args.fresh:
            forget_results(modules)
        names = [f"{_module_name(m)}.*" for m in modules] if args.module else []
        if args.retest or args.unchecked:
            status = results()
            chosen = (set(live_mutants(status, argued())) if args.retest else set()) | (
                {n for n, s in status.items() if s == "not checked"} if args.unchecked
                else set())
            names = sorted(n for n in chosen if any(_module_file(n) == m for m in modules))
            if not names:
                print("mutation: no mutant to run")
                return 0
        return run(names, args.jobs)
    if args.command == "report":
        return report(args.survivors, args.modules)
    proc = mutmut("show", args.name)
    print(proc.stdout or proc.stderr, end="")
    return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main())
