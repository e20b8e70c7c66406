#!/usr/bin/env python3
"""Mutation testing of the firmware's host-tested C: bp_protocol.c and bp_device.c.

Each mutant changes one token (or one condition, or deletes one statement) of a
source file, is built in a temporary copy of firmware/ (the tree is never touched)
and run against the host tests, ``make -C COPY VECTORS=docs/protocol_vectors.json
check``. A mutant the tests fail on is killed; one they pass survives; one that does
not compile is not viable (it says nothing about the tests). main.cpp needs simavr
and stays with the hand-written mutants of firmware/test/mutants.sh.

    python tools/mutate_c.py                run every mutant without a result yet
    python tools/mutate_c.py ID...          run these mutants (again)
    python tools/mutate_c.py --rerun        run every mutant again
    python tools/mutate_c.py --list         the mutants, with their last result
    python tools/mutate_c.py --show ID      the diff of one mutant
    python tools/mutate_c.py --summary      counts per file, and the survivors

Results go to firmware/build/mutation-c.json after each mutant, so a run stopped with
Ctrl-C resumes where it stopped. A mutant's id is made from the text of the line it
changes, so editing a line gives new ids to that line's mutants only. A survivor (or
a timeout) is tried again once the tests have changed since its result. Survivors
that cannot change behaviour are listed, with the reason, in
firmware/test/mutation_equivalent.toml; --summary counts them as equivalent. Exits 1 while a
mutant survives that is not listed there.

The operators, on tokens (comments, string and character literals and preprocessor
lines are never mutated; C is tokenized, not parsed):
    relational  < <= > >= == != : the boundary moved (< to <=) and the test negated
    arithmetic  binary + - * / %, compound += -= *= /=, ++ and --
    logical     && and || swapped, a ! removed
    constant    an integer literal + 1 and - 1 (so 0 -> 1 and 1 -> 0)
    negate      if (x) and while (x) -> (!(x))
    delete      an expression statement (not a declaration, not a return or a jump)
"""

from __future__ import annotations

import argparse
import bisect
import collections
import difflib
import hashlib
import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "firmware"
SOURCES = ("firmware/src/bp_protocol.c", "firmware/src/bp_device.c")
VECTORS = ROOT / "docs" / "protocol_vectors.json"
RESULTS = FIRMWARE / "build" / "mutation-c.json"
EQUIVALENT = ROOT / "firmware" / "test" / "mutation_equivalent.toml"
# The suite takes ~1 s to build and well under 1 s to run: a mutant still running
# after this is in a loop that does not end.
TIMEOUT_S = 30.0
JOBS = 2

# ------------------------------------------------------------------- tokens

TOKEN = re.compile(r"""
    (?P<space>\s+)
  | (?P<comment>//[^\n]*|/\*.*?\*/)
  | (?P<literal>"(?:\\.|[^"\\\n])*"|'(?:\\.|[^'\\\n])*')
  | (?P<float>(?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?[fFlL]?|\d+[eE][+-]?\d+[fFlL]?)
  | (?P<number>(?:0[xX][0-9a-fA-F]+|\d+)[uUlL]*)
  | (?P<name>[A-Za-z_]\w*)
  | (?P<punct><<=|>>=|->|\+\+|--|<<|>>|<=|>=|==|!=|&&|\|\||[-+*/%&|^]=|\.\.\.|\S)
""", re.S | re.X)
PREPROCESSOR = re.compile(r"#(?:\\\n|[^\n])*")

KEYWORDS = frozenset("""auto break case char const continue default do double else enum
    extern float for goto if inline int long register restrict return short signed sizeof
    static struct switch typedef union unsigned void volatile while _Bool""".split())
TYPE_WORDS = frozenset("""char short int long signed unsigned float double void _Bool
    const volatile struct union enum""".split())
# A statement that starts with one of these is not an expression statement.
NOT_EXPRESSION = KEYWORDS - {"sizeof"}


@dataclass(frozen=True)
class Token:
    kind: str  # name, number, float, literal, punct
    text: str
    start: int
    end: int


def tokenize(src: str) -> list[Token]:
    """The tokens that matter: no spaces, comments or preprocessor lines."""
    out: list[Token] = []
    pos, line_start = 0, True
    while pos < len(src):
        if line_start and src[pos] == "#":
            pos = PREPROCESSOR.match(src, pos).end()
            continue
        m = TOKEN.match(src, pos)
        kind = m.lastgroup
        if kind == "space":
            line_start = line_start or "\n" in m.group()
        else:
            line_start = False
            if kind != "comment":
                out.append(Token(kind, m.group(), m.start(), m.end()))
        pos = m.end()
    return out


def is_type_name(tok: Token) -> bool:
    return tok.kind == "name" and (tok.text in TYPE_WORDS or tok.text.endswith("_t"))


class TokenView:
    """The token list with what the operators ask of it: matching parentheses, and
    whether an operator token stands between two operands."""

    def __init__(self, src: str):
        self.src = src
        self.tokens = tokenize(src)
        self.match: dict[int, int] = {}
        stack: list[int] = []
        for i, t in enumerate(self.tokens):
            if t.text in ("(", "["):
                stack.append(i)
            elif t.text in (")", "]") and stack:
                j = stack.pop()
                self.match[i], self.match[j] = j, i

    def is_cast(self, close: int) -> bool:
        """The ')' at close ends a cast such as (uint16_t) or (const uint8_t *)."""
        inner = self.tokens[self.match.get(close, close) + 1:close]
        return bool(inner) and all(is_type_name(t) or t.text == "*" for t in inner)

    def is_binary(self, i: int) -> bool:
        """Token i has an operand on its left: not a unary - or *, nor a pointer's *."""
        if i == 0:
            return False
        left = self.tokens[i - 1]
        if left.text in (")", "]"):
            return not (left.text == ")" and self.is_cast(i - 1))
        if left.kind in ("number", "float", "literal"):
            return True
        return left.kind == "name" and left.text not in KEYWORDS and not is_type_name(left)


# ---------------------------------------------------------------- operators

RELATIONAL = {"<": ("<=", ">="), "<=": ("<", ">"), ">": (">=", "<="), ">=": (">", "<"),
              "==": ("!=",), "!=": ("==",)}
ARITHMETIC = {"+": "-", "-": "+", "*": "/", "/": "*", "%": "*"}
COMPOUND = {"+=": "-=", "-=": "+=", "*=": "/=", "/=": "*=", "++": "--", "--": "++"}
LOGICAL = {"&&": "||", "||": "&&"}


def token_edits(view: TokenView):
    """(operator, start, end, replacement) for the operators that change one token."""
    for i, t in enumerate(view.tokens):
        if t.kind == "punct":
            for new in RELATIONAL.get(t.text, ()):
                yield "relational", t.start, t.end, new
            if t.text in ARITHMETIC and view.is_binary(i):
                yield "arithmetic", t.start, t.end, ARITHMETIC[t.text]
            if t.text in COMPOUND:
                yield "arithmetic", t.start, t.end, COMPOUND[t.text]
            if t.text in LOGICAL:
                yield "logical", t.start, t.end, LOGICAL[t.text]
            if t.text == "!":
                yield "logical", t.start, t.end, ""
        elif t.kind == "number":
            for new in shifted_constants(t.text):
                yield "constant", t.start, t.end, new


def shifted_constants(text: str) -> list[str]:
    """The literal + 1 and - 1 (never below 0), in its own base, case and suffix."""
    digits = text.rstrip("uUlL")
    suffix = text[len(digits):]
    hex_ = digits[:2] in ("0x", "0X")
    value = int(digits, 16 if hex_ else 10)
    out = []
    for v in (value + 1, value - 1):
        if v < 0:
            continue
        if hex_:
            body = format(v, "x" if digits[2:].islower() else "X").zfill(len(digits) - 2)
            out.append(digits[:2] + body + suffix)
        else:
            out.append(str(v) + suffix)
    return out


def negated_conditions(view: TokenView):
    toks = view.tokens
    for i, t in enumerate(toks[:-1]):
        if t.text in ("if", "while") and toks[i + 1].text == "(" and i + 1 in view.match:
            first, last = toks[i + 2], toks[view.match[i + 1] - 1]
            cond = view.src[first.start:last.end]
            yield "negate", first.start, last.end, f"!({cond})"


def statement_starts(view: TokenView) -> dict[int, str]:
    """For each token that ends a statement's context (';', '{', '}', a control
    header's ')', else, do, a case label's ':'), what a deleted statement right
    after it becomes: nothing inside a block, '{ }' as a body ('if (x) ;' warns)."""
    toks, out = view.tokens, {}
    label = False
    for i, t in enumerate(toks):
        if t.text in (";", "{", "}"):
            out[i] = ""
        elif t.text in ("else", "do"):
            out[i] = "{ }"
        elif t.text in ("if", "while", "for", "switch") and i + 1 in view.match:
            out[view.match[i + 1]] = "{ }"
        elif t.text in ("case", "default"):
            label = True
        elif t.text == ":" and label:
            out[i], label = ";", False
    return out


def deleted_statements(view: TokenView):
    toks, starts = view.tokens, statement_starts(view)
    depth, after = 0, -1  # paren depth; the token the current statement follows
    for i, t in enumerate(toks):
        if t.text in ("(", "["):
            depth += 1
        elif t.text in (")", "]"):
            depth -= 1
        if depth == 0 and t.text == ";" and i - after > 1:
            first, second = toks[after + 1], toks[after + 2]
            declaration = is_type_name(first) and (second.kind == "name" or second.text == "*")
            if first.text not in NOT_EXPRESSION and not declaration:
                yield "delete", first.start, t.end, starts.get(after, "")
        if depth == 0 and i in starts:
            after = i


# ------------------------------------------------------------------ mutants


@dataclass(frozen=True)
class Mutant:
    file: str  # relative to ROOT
    id: str
    op: str
    line: int  # 1-based, of the first changed character
    start: int
    end: int
    replacement: str
    # The text the offsets refer to, read once: the file may be edited during a run.
    source: str = field(repr=False, compare=False)

    def apply(self) -> str:
        return self.source[:self.start] + self.replacement + self.source[self.end:]

    def lines(self) -> tuple[str, str]:
        """The changed line before and after (the first one, if several)."""
        old = self.source.splitlines()[self.line - 1]
        new = self.apply().splitlines()[self.line - 1]
        return old.strip(), new.strip()

    def describe(self) -> str:
        """One line: the changed line as the mutant has it."""
        old, new = self.lines()
        return f"(deleted) {old}" if self.op == "delete" and not new else new

    def diff(self) -> str:
        return "".join(difflib.unified_diff(
            self.source.splitlines(True), self.apply().splitlines(True),
            f"a/{self.file}", f"b/{self.file}", n=2))


def mutants_of(rel: str) -> list[Mutant]:
    src = (ROOT / rel).read_text()
    view = TokenView(src)
    edits = sorted({*token_edits(view), *negated_conditions(view), *deleted_statements(view)},
                   key=lambda e: (e[1], e[0], e[3]))
    line_starts = [0] + [m.end() for m in re.finditer("\n", src)]
    lines = src.splitlines()
    seen: collections.Counter[str] = collections.Counter()
    occurrence = {}  # line number -> how many identical lines came before it
    for n, text in enumerate(lines, 1):
        occurrence[n] = seen[text.strip()]
        seen[text.strip()] += 1
    out = []
    for op, start, end, new in edits:
        line = bisect.bisect_right(line_starts, start)
        text = lines[line - 1]
        column = start - line_starts[line - 1] - (len(text) - len(text.lstrip()))
        key = f"{rel}|{text.strip()}|{occurrence[line]}|{column}|{op}|{new}"
        digest = hashlib.sha1(key.encode()).hexdigest()[:8]
        out.append(Mutant(rel, f"{op[:3]}-{digest}", op, line, start, end, new, src))
    return out


def all_mutants() -> list[Mutant]:
    return [m for rel in SOURCES for m in mutants_of(rel)]


# ----------------------------------------------------------------- results


def tests_fingerprint() -> str:
    """What a survivor's result depends on besides its own line: the tests."""
    h = hashlib.sha1()
    tests = sorted([*(FIRMWARE / "test").glob("*.[ch]"), FIRMWARE / "Makefile", VECTORS])
    for path in tests:
        h.update(path.name.encode() + path.read_bytes())
    return h.hexdigest()[:12]


def load_results() -> dict[str, dict[str, dict]]:
    if not RESULTS.exists():
        return {}
    return json.loads(RESULTS.read_text()).get("mutants", {})


def save_results(results: dict[str, dict[str, dict]]) -> None:
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    tmp = RESULTS.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"format": 1, "mutants": results}, indent=1, sort_keys=True))
    os.replace(tmp, RESULTS)  # never a half-written file, whenever the run stops


def load_equivalent() -> dict[tuple[str, str], dict]:
    if not EQUIVALENT.exists():
        return {}
    entries = tomllib.loads(EQUIVALENT.read_text()).get("equivalent", [])
    return {(e["file"], e["id"]): e for e in entries}


# ------------------------------------------------------------------ running


class Runner:
    """Builds and tests mutants in temporary copies of firmware/, JOBS at a time."""

    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s
        self.stop = threading.Event()
        self._procs: set[subprocess.Popen] = set()
        self._lock = threading.Lock()

    def kill_all(self) -> None:
        self.stop.set()
        with self._lock:
            for proc in self._procs:
                _kill(proc)

    def _make(self, copy: Path, *args: str) -> tuple[int | None, str]:
        """(exit code, output) of make in copy; None if it ran out of time or was stopped."""
        proc = subprocess.Popen(["make", "-s", "-C", str(copy), *args],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, start_new_session=True)
        with self._lock:
            self._procs.add(proc)
        try:
            out, _ = proc.communicate(timeout=self.timeout_s)
            return proc.returncode, out
        except subprocess.TimeoutExpired:
            _kill(proc)
            return None, proc.communicate()[0]
        finally:
            with self._lock:
                self._procs.discard(proc)

    def run(self, mutant: Mutant | None) -> tuple[str, str] | None:
        """(status, first line that says why), or None if stopped. Without a mutant,
        the firmware as it is: "survived" then means its tests pass."""
        with tempfile.TemporaryDirectory(prefix="ballplate-mutate-c.") as tmp:
            copy = Path(tmp)
            for part in ("src", "test"):
                shutil.copytree(FIRMWARE / part, copy / part)
            shutil.copy(FIRMWARE / "Makefile", copy / "Makefile")
            if mutant is not None:
                path = copy / Path(mutant.file).relative_to("firmware")
                path.write_text(mutant.apply())
            code, out = self._make(copy, "build/host_tests")
            if self.stop.is_set():
                return None
            if code is None:
                return "timed out", f"the build took over {self.timeout_s:g} s"
            if code != 0:
                return "not viable", _why(out)
            code, out = self._make(copy, f"VECTORS={VECTORS}", "check")
        if self.stop.is_set():
            return None
        if code is None:
            return "timed out", f"still running after {self.timeout_s:g} s"
        if code:
            return "killed", _why(out)
        return "survived", ""


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # make and the test binary it started
    except ProcessLookupError:
        pass


def _why(out: str) -> str:
    """The line of make's output that says what went wrong: a failed check, a
    sanitizer's report, a compiler error; else the last one."""
    lines = [ln.strip() for ln in out.splitlines() if ln.strip()]
    for word in ("FAIL", "ERROR:", "runtime error", "error:"):
        hit = next((ln for ln in lines if word in ln), None)
        if hit:
            return hit[:160]
    return lines[-1][:160] if lines else ""


def due(mutants: list[Mutant], results: dict, fingerprint: str, rerun: bool) -> list[Mutant]:
    """The mutants to run: without a result, or a survivor of older tests."""
    out = []
    for m in mutants:
        r = results.get(m.file, {}).get(m.id)
        stale = r is not None and r["status"] in ("survived", "timed out") \
            and r.get("tests") != fingerprint
        if rerun or r is None or stale:
            out.append(m)
    return out


def run_all(todo: list[Mutant], results: dict, jobs: int, timeout_s: float) -> int:
    """Runs todo, saving each result as it comes; 130 if stopped with Ctrl-C."""
    runner = Runner(timeout_s)
    fingerprint = tests_fingerprint()
    work: queue.SimpleQueue[Mutant] = queue.SimpleQueue()
    for m in todo:
        work.put(m)
    counts: collections.Counter[str] = collections.Counter()
    lock = threading.Lock()

    def worker() -> None:
        while not runner.stop.is_set():
            try:
                m = work.get_nowait()
            except queue.Empty:
                return
            t0 = time.monotonic()
            outcome = runner.run(m)
            if outcome is None:
                return  # stopped: this mutant has no result
            with lock:
                results.setdefault(m.file, {})[m.id] = {
                    "status": outcome[0], "why": outcome[1], "line": m.line, "op": m.op,
                    "mutant": m.describe(), "tests": fingerprint,
                    "seconds": round(time.monotonic() - t0, 2)}
                save_results(results)
                counts[outcome[0]] += 1
                print(f"[{sum(counts.values())}/{len(todo)}] killed {counts['killed']}, "
                      f"survived {counts['survived']}, timed out {counts['timed out']}, "
                      f"not viable {counts['not viable']}   {m.id} {m.file}:{m.line} "
                      f"{outcome[0]}", flush=True)

    threads = [threading.Thread(target=worker, daemon=True) for _ in range(jobs)]
    try:
        baseline = runner.run(None)
        if baseline is not None and baseline[0] != "survived":
            sys.exit(f"mutate_c: the firmware as it is fails its host tests: {baseline}")
        for t in threads:
            t.start()
        while any(t.is_alive() for t in threads):
            for t in threads:
                t.join(0.2)
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C: still clean up
        runner.kill_all()
        for t in threads:
            if t.is_alive():
                t.join()
        print(f"\nstopped: {sum(counts.values())} new results saved in "
              f"{RESULTS.relative_to(ROOT)}; run again to go on", file=sys.stderr)
        return 130
    return 0


# ----------------------------------------------------------------- reports


def verdict(m: Mutant, results: dict, equivalent: dict) -> str:
    r = results.get(m.file, {}).get(m.id)
    if r is None:
        return "not run"
    if r["status"] == "survived" and (m.file, m.id) in equivalent:
        return "equivalent"
    return r["status"]


def summary(mutants: list[Mutant], results: dict, equivalent: dict) -> int:
    columns = ("killed", "survived", "equivalent", "timed out", "not viable", "not run")
    print(f"{'file':30} {'total':>6}" + "".join(f" {c:>10}" for c in columns))
    by_file = collections.defaultdict(collections.Counter)
    for m in mutants:
        by_file[m.file][verdict(m, results, equivalent)] += 1
    for rel in SOURCES:
        c = by_file[rel]
        print(f"{rel:30} {sum(c.values()):6}" + "".join(f" {c[k]:10}" for k in columns))
    survivors = [m for m in mutants if verdict(m, results, equivalent) == "survived"]
    for status, title in (("survived", "survived (kill it with a test, or argue it in "
                                       f"{EQUIVALENT.relative_to(ROOT)})"),
                          ("timed out", "timed out")):
        shown = [m for m in mutants if verdict(m, results, equivalent) == status]
        print(f"\n{title}:" if shown else "", end="")
        for m in shown:
            old, new = m.lines()
            print(f"\n  {m.file}:{m.line}  {m.id}  {m.op}\n      - {old}\n      + {new}", end="")
    print()
    _check_equivalent(mutants, results, equivalent)
    unfinished = sum(by_file[rel]["not run"] for rel in SOURCES)
    return 1 if survivors or unfinished else 0


def _check_equivalent(mutants: list[Mutant], results: dict, equivalent: dict) -> None:
    """Entries that no longer fit: the mutant is gone, was killed, or is another one."""
    current = {(m.file, m.id): m for m in mutants}
    for key, e in equivalent.items():
        m = current.get(key)
        if m is None:
            print(f"warning: {EQUIVALENT.name}: {key[0]} {key[1]} is no mutant any more "
                  "(its line changed): remove the entry")
            continue
        status = results.get(m.file, {}).get(m.id, {}).get("status")
        if status == "killed":
            print(f"warning: {EQUIVALENT.name}: {m.id} is listed as equivalent but the "
                  "tests kill it: remove the entry")
        if e.get("mutant") and e["mutant"] != m.describe():
            print(f"warning: {EQUIVALENT.name}: {m.id}: the entry's mutant line differs "
                  f"from {m.describe()!r}")


def list_mutants(mutants: list[Mutant], results: dict, equivalent: dict) -> None:
    for m in mutants:
        print(f"{m.id}  {m.file}:{m.line:<4} {m.op:10} {verdict(m, results, equivalent):10}"
              f"  {m.describe()}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("ids", nargs="*", help="run these mutants (again)")
    ap.add_argument("--list", action="store_true", help="list the mutants")
    ap.add_argument("--show", metavar="ID", help="the diff of one mutant")
    ap.add_argument("--summary", action="store_true", help="counts and survivors")
    ap.add_argument("--rerun", action="store_true", help="run every mutant again")
    ap.add_argument("--jobs", type=int, default=JOBS, help=f"in parallel (default {JOBS})")
    ap.add_argument("--timeout", type=float, default=TIMEOUT_S,
                    help=f"seconds per mutant (default {TIMEOUT_S:g})")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # --list | head: no traceback
    mutants = all_mutants()
    results, equivalent = load_results(), load_equivalent()
    if args.show:
        m = next((m for m in mutants if m.id == args.show), None)
        if m is None:
            return f"mutate_c: no mutant {args.show} (see --list)"
        print(f"{m.id}: {m.op}, {verdict(m, results, equivalent)}")
        print(m.diff(), end="")
        return 0
    if args.list:
        list_mutants(mutants, results, equivalent)
        return 0
    if not args.summary:
        if args.ids:
            unknown = set(args.ids) - {m.id for m in mutants}
            if unknown:
                return f"mutate_c: no mutant {', '.join(sorted(unknown))} (see --list)"
            todo = [m for m in mutants if m.id in args.ids]
        else:
            todo = due(mutants, results, tests_fingerprint(), args.rerun)
        print(f"mutate_c: {len(todo)} of {len(mutants)} mutants to run, {args.jobs} at a time")
        if todo and run_all(todo, results, args.jobs, args.timeout):
            return 130
        _prune(results, mutants)
    return summary(mutants, results, equivalent)


def _prune(results: dict, mutants: list[Mutant]) -> None:
    """Forget the results of mutants that are gone (their line was edited)."""
    current = {(m.file, m.id) for m in mutants}
    for rel in list(results):
        results[rel] = {i: r for i, r in results[rel].items() if (rel, i) in current}
    save_results(results)


if __name__ == "__main__":
    sys.exit(main())
