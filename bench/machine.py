"""The machine line every benchmark prints above its table; bench/results.json."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results.json"


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def describe() -> str:
    try:
        load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        load = "n/a"
    return (
        f"- machine: {platform.platform()}, CPU: {cpu_model()}, {os.cpu_count()} logical "
        f"CPUs\n- Python {platform.python_version()} ({platform.python_implementation()}), "
        f"load average at start {load}"
    )


def cpu_seconds(pid: int) -> float:
    """User + system CPU time (s) a process has used so far, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def stolen_cpu_s() -> float:
    """CPU time (s) the hypervisor has taken from this machine's CPUs so far, over all
    of them (/proc/stat's steal): time in which nothing inside the machine ran."""
    fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    return int(fields[8]) / os.sysconf("SC_CLK_TCK")


def update_results(entries: dict, path: Path = RESULTS, replace_prefix: str = "") -> None:
    """Merge ``{key: {value, unit, goal, met}}`` into results.json; other benches'
    keys stay, except those starting with ``replace_prefix`` (a bench's own, which
    ``entries`` replaces as a whole)."""
    data = json.loads(path.read_text()) if path.exists() else {}
    if replace_prefix:
        data = {k: v for k, v in data.items() if not k.startswith(replace_prefix)}
    data.update(entries)
    path.write_text(json.dumps(data, indent=1, ensure_ascii=False) + "\n")


def replace_section(docs: Path, name: str, text: str) -> None:
    """Put ``text`` between the ``<!-- name:begin -->`` and ``<!-- name:end -->``
    markers of ``docs`` (appended, with its markers, when they are not there yet)."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    body = docs.read_text()
    section = f"{begin}\n{text}\n{end}"
    if begin in body:
        head, rest = body.split(begin, 1)
        body = head + section + rest.split(end, 1)[1]
    else:
        body = body.rstrip("\n") + "\n\n" + section + "\n"
    docs.write_text(body)


def publish_goals(section: str, heading: str, text: str, results: dict, write: bool) -> None:
    """Print a bench's table and its goals; with ``write``, also put them in
    docs/benchmarks.md (between the ``section`` markers, under ``heading``) and the
    goals in results.json (its ``section.*`` keys replaced as a whole)."""
    print(text)
    for k, v in results.items():
        print(f"{k}: {v['value']} {v['unit']} (goal {v['goal']}, met {v['met']})")
    if not write:
        return
    goals = "\n".join(f"- `{k}`: {v['value']} {v['unit']} (goal {v['goal']}; "
                      f"{'met' if v['met'] else 'not met'})" for k, v in results.items())
    replace_section(RESULTS.parents[1] / "docs" / "benchmarks.md", section,
                    f"## {heading}\n\n{text}\n\n{goals}")
    update_results(results, RESULTS, replace_prefix=f"{section}.")
