"""What a rosbag2 MCAP file says about a topic: schema text, type hash, QoS; no rclpy.

The schema text is built from the installed ``.msg`` files exactly as rosbag2's
local message definition source builds it, so tools that decode from the embedded
definitions (Foxglove, ``rosbags``' AnyReader, ``mcap_ros2``) read our bags as
they read rosbag2's:

* the root type's ``.msg`` text, unchanged (with its trailing newline);
* then, depth first, every dependency not written yet, in the sorted order of the
  type names as they appear in the field declarations: ``"\\n"``, a line of 80
  ``=``, ``MSG: pkg/Type`` (the name as written in the field) and its text.

Packages are found as ament_index does: the first prefix on ``AMENT_PREFIX_PATH``
that registers the package.
"""

from __future__ import annotations

import importlib
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

SEPARATOR = "=" * 80 + "\n"
# Field types in a .msg text ("pkg/Type" in "pkg/Type[] name"), the same pattern
# rosbag2 uses; comment lines never match because '#' is not a type character.
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string",
})
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")


class DefinitionNotFoundError(LookupError):
    """No installed .msg file for a type."""


def _prefixes() -> list[Path]:
    return [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def share_directory(package: str) -> Path:
    """share/<package> of the first prefix whose ament index registers it."""
    for prefix in _prefixes():
        if (prefix / "share" / "ament_index" / "resource_index" / "packages" / package).exists():
            return prefix / "share" / package
    raise DefinitionNotFoundError(f"package {package} is not on AMENT_PREFIX_PATH")


def _split(type_name: str) -> tuple[str, str, str]:
    m = _TYPE_NAME.match(type_name)
    if not m:
        raise ValueError(f"not a ROS type name: {type_name!r}")
    return m.group(1), m.group(2) or "msg", m.group(3)


def msg_text(type_name: str) -> str:
    """The installed .msg text of ``pkg/Type`` or ``pkg/msg/Type``."""
    package, namespace, name = _split(type_name)
    path = share_directory(package) / namespace / f"{name}.msg"
    if not path.is_file():
        raise DefinitionNotFoundError(f"no {path}")
    return path.read_bytes().decode()


def dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text, sorted as rosbag2 sorts them."""
    found = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        found.add(t if "/" in t else f"{package}/{t}")
    return sorted(found)


def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of a type, in rosbag2's layout."""
    seen: set[str] = set()

    def expand(name: str, depth: int) -> str:
        if depth <= 0:
            raise ValueError(f"message definition of {type_name} nests too deep")
        text = msg_text(name)
        out = [text]
        for dep in dependencies(text, _split(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out.append("\n" + SEPARATOR + f"MSG: {dep}\n" + expand(dep, depth - 1))
        return "".join(out)

    return expand(type_name, 50)


def type_hash(type_name: str) -> str:
    """The RIHS01 type description hash rosidl installs beside the .msg file."""
    package, namespace, name = _split(type_name)
    path = share_directory(package) / namespace / f"{name}.json"
    try:
        hashes = json.loads(path.read_text())["type_hashes"]
    except (OSError, ValueError, KeyError):
        return ""
    full = f"{package}/{namespace}/{name}"
    return next((h["hash_string"] for h in hashes if h["type_name"] == full), "")


# ------------------------------------------------------------------------- QoS

# rmw's enum values, for metadata written before version 9 (integers) and for
# rclpy's QoSProfile, which holds the same integers.
HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
               4: "best_available"}
DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
              4: "best_available"}
LIVELINESS = {0: "system_default", 1: "automatic", 2: "manual_by_node", 3: "manual_by_topic",
              4: "unknown", 5: "best_available"}
INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE


@dataclass(frozen=True)
class Qos:
    """One offered QoS profile, with the policies as rmw's names."""

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False


def _name(table: dict[int, str], value) -> str:
    if isinstance(value, int):
        return table.get(value, "unknown")
    return str(value).lower()


def _duration_ns(d) -> int:
    if not isinstance(d, dict):
        return INFINITE_NS
    ns = int(d.get("sec", 0)) * 1_000_000_000 + int(d.get("nsec", 0))
    # Foxy-era "infinite" values (Fast DDS {0x7FFFFFFF, 0xFFFFFFFF}, Cyclone 2^63-1 ns).
    return INFINITE_NS if ns >= 0x7FFFFFFF * 1_000_000_000 else ns


def qos_from_dict(d: dict) -> Qos:
    """A profile as metadata.yaml holds it, integers (versions ≤ 8) or names (9)."""
    return Qos(
        history=_name(HISTORY, d.get("history", 3)),
        depth=int(d.get("depth", 0)),
        reliability=_name(RELIABILITY, d.get("reliability", 3)),
        durability=_name(DURABILITY, d.get("durability", 3)),
        deadline_ns=_duration_ns(d.get("deadline")),
        lifespan_ns=_duration_ns(d.get("lifespan")),
        liveliness=_name(LIVELINESS, d.get("liveliness", 4)),
        liveliness_lease_ns=_duration_ns(d.get("liveliness_lease_duration")),
        avoid_ros_namespace_conventions=bool(d.get("avoid_ros_namespace_conventions", False)),
    )


def parse_qos_yaml(text: str) -> list[Qos]:
    """``offered_qos_profiles`` (a YAML string in metadata and channel metadata)."""
    import yaml

    if not text or not text.strip():
        return []
    items = yaml.safe_load(text)
    if not isinstance(items, list):
        raise ValueError(f"offered_qos_profiles is not a list: {text[:60]!r}")
    return [qos_from_dict(i) for i in items]


def qos_yaml(profiles: list[Qos]) -> str:
    """The YAML string rosbag2 (metadata version 9) writes for offered QoS profiles."""

    def duration(ns: int, indent: str) -> str:
        sec, nsec = divmod(ns, 1_000_000_000)
        return f"\n{indent}  sec: {sec}\n{indent}  nsec: {nsec}"

    items = []
    for q in profiles:
        items.append(
            f"- history: {q.history}\n  depth: {q.depth}\n  reliability: {q.reliability}\n"
            f"  durability: {q.durability}\n  deadline:{duration(q.deadline_ns, '  ')}\n"
            f"  lifespan:{duration(q.lifespan_ns, '  ')}\n  liveliness: {q.liveliness}\n"
            f"  liveliness_lease_duration:{duration(q.liveliness_lease_ns, '  ')}\n"
            f"  avoid_ros_namespace_conventions: "
            f"{'true' if q.avoid_ros_namespace_conventions else 'false'}"
        )
    return "\n".join(items)


def _ns(d) -> int:
    return int(d.nanoseconds)


def qos_of(profile) -> Qos:
    """An rclpy QoSProfile (read by its attributes) → the bag's Qos record."""
    return Qos(
        history=HISTORY.get(int(profile.history), "unknown"), depth=int(profile.depth),
        reliability=RELIABILITY.get(int(profile.reliability), "unknown"),
        durability=DURABILITY.get(int(profile.durability), "unknown"),
        deadline_ns=_ns(profile.deadline), lifespan_ns=_ns(profile.lifespan),
        liveliness=LIVELINESS.get(int(profile.liveliness), "unknown"),
        liveliness_lease_ns=_ns(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


class TypeNotInstalledError(LookupError):
    """A message type whose Python package is not installed here."""


def message_class(type_name: str):
    """The Python class of ``pkg/msg/Type`` or ``pkg/Type`` (the spelling older rosbag2
    wrote); TypeNotInstalledError names the package to install, ValueError a name that is
    not a type. (rosidl_runtime_py, which does this, is not always there.)"""
    package, namespace, name = _split(type_name)
    try:
        return getattr(importlib.import_module(f"{package}.{namespace}"), name)
    except (ImportError, AttributeError):
        raise TypeNotInstalledError(
            f"type {package}/{namespace}/{name} is not installed (on Jazzy: "
            f"apt install ros-jazzy-{package.replace('_', '-')})") from None
