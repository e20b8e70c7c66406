"""A node graph described in YAML, started as `ros2 run` would start it.

One description (``config/sim_graph.yaml``) serves the demo runner and
``launch/sim.launch.py``.  Pure Python: no rclpy, only processes.
"""

from __future__ import annotations

import os
import signal
import subprocess
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import yaml


@dataclass(frozen=True)
class NodeSpec:
    package: str
    executable: str
    namespace: str = ""
    parameters: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class GraphSpec:
    nodes: tuple[NodeSpec, ...]
    params_file: Path | None
    #: Loaded after ``params_file`` by every node (later files win): a rig's own
    #: parameters, e.g. config/rig.yaml from ``identify``.
    extra_params_files: tuple[Path, ...] = ()

    @property
    def params_files(self) -> tuple[Path, ...]:
        """Every parameters file, in the order the nodes load them."""
        return tuple(p for p in (self.params_file, *self.extra_params_files) if p is not None)

    def with_params_file(self, path: Path) -> GraphSpec:
        """This graph with ``path`` loaded on top of its files."""
        return replace(self, extra_params_files=(*self.extra_params_files, Path(path)))

    def node(self, executable: str) -> NodeSpec:
        for n in self.nodes:
            if n.executable == executable:
                return n
        raise KeyError(f"no node '{executable}' in the graph")


def load_graph(path: str | Path) -> GraphSpec:
    """Read a graph description; ValueError with the reason if it is malformed."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"cannot read graph description {path}: {exc}") from exc
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), list):
        raise ValueError(f"{path}: expected a mapping with a 'nodes' list")
    nodes = []
    for i, n in enumerate(data["nodes"]):
        if not isinstance(n, dict) or "package" not in n or "executable" not in n:
            raise ValueError(f"{path}: node {i} needs 'package' and 'executable'")
        nodes.append(
            NodeSpec(
                package=str(n["package"]),
                executable=str(n["executable"]),
                namespace=str(n.get("namespace", "")),
                parameters=dict(n.get("parameters") or {}),
            )
        )
    pf = data.get("params_file")
    return GraphSpec(tuple(nodes), (path.parent / pf).resolve() if pf else None)


def find_executable(package: str, executable: str) -> Path:
    """``<prefix>/lib/<package>/<executable>`` on AMENT_PREFIX_PATH, as `ros2 run` looks."""
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "lib" / package / executable
        if prefix and candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise FileNotFoundError(
        f"executable '{executable}' of package '{package}' not found on AMENT_PREFIX_PATH; "
        "run `make setup` and `source env.sh`"
    )


def ros_value(v: Any) -> str:
    """A parameter value as `-p name:=value` expects it (YAML)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(ros_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def ros_args(
    params_file: Path | None, namespace: str = "", parameters: dict[str, Any] | None = None,
    extra_params_files: tuple[str, ...] = (),
) -> list[str]:
    """``--ros-args`` for a node: its parameter files (later ones win), namespace and
    ``-p`` overrides (which win over every file)."""
    args = ["--ros-args"]
    for path in (params_file, *extra_params_files):
        if path is not None:
            args += ["--params-file", str(path)]
    if namespace:
        args += ["-r", f"__ns:={namespace}"]
    for k, v in (parameters or {}).items():
        args += ["-p", f"{k}:={ros_value(v)}"]
    return args


def command(spec: NodeSpec, params_file: Path | None, overrides: dict[str, Any] | None = None,
            extra_params_files: tuple[Path, ...] = ()):
    """The argv that `ros2 run <pkg> <exe> --ros-args …` would execute."""
    params = {**spec.parameters, **(overrides or {})}
    return [str(find_executable(spec.package, spec.executable)),
            *ros_args(params_file, spec.namespace, params, extra_params_files)]


class Processes:
    """Started node processes; ``stop()`` sends SIGINT (Ctrl-C) and waits."""

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, argv: list[str], env: dict, log: IO[bytes] | None = None):
        p = subprocess.Popen(
            argv, env=env, stdin=subprocess.DEVNULL,
            stdout=log or subprocess.DEVNULL, stderr=subprocess.STDOUT if log else None,
        )
        self.procs.append((name, p))
        return p

    def dead(self) -> list[tuple[str, int]]:
        return [(n, p.returncode) for n, p in self.procs if p.poll() is not None]

    def stop(self, timeout_s: float = 5.0) -> dict[str, int | None]:
        """SIGINT every process, then wait; one that hangs is killed (code None)."""
        for _, p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        codes: dict[str, int | None] = {}
        for name, p in self.procs:
            try:
                codes[name] = p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
                codes[name] = None
        return codes
