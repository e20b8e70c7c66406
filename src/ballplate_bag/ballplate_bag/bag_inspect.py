"""``inspect``: what a bag holds, as ``ros2 bag info`` prints it, plus the run's metrics.

    ros2 run ballplate_bag inspect runs/<timestamp>/bag
    ros2 run ballplate_bag inspect --json some_bag/
    ros2 run ballplate_bag inspect --repair killed_bag/

Reads bags of this recorder and of ``ros2 bag record -s mcap`` (metadata versions
4 to 9, split files, compressed chunks, QoS as integers or names) and bare
``.mcap`` files.  For a ballplate bag (``ball/position``, ``reference`` and
``servo/command`` recorded) it adds the tracking metrics ``report.json`` holds and
writes ``plot.png``.  No ROS needed: this module never imports rclpy.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ballplate_bag.bag_io import Bag, BagError, open_bag, repair
from ballplate_bag.bag_schema import qos_yaml
from ballplate_common import cdr
from ballplate_studies import metrics as metrics_mod

# custom_data keys the demo stores, so a bag alone gives the report's figures.
KEY_H = "ballplate.h"
KEY_U_LIMIT = "ballplate.u_limit_rad"
# The run's window: its t = 0 as a stamp (ns; absent, the bag's first measurement)
# and its length from there (s): what a runner cut, the metrics cut too.
KEY_START = "ballplate.start_ns"
KEY_DURATION = "ballplate.duration_s"
KEY_TITLE = "ballplate.title"


# ---------------------------------------------------------------------- facts


def _iso(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).isoformat(timespec="milliseconds")


SERVICE_EVENT_SUFFIX = "/_service_event"  # rosbag2 records a service as <name>/_service_event
# service_msgs/msg/ServiceEventInfo.event_type, the first byte after the encapsulation.
REQUEST_EVENTS, RESPONSE_EVENTS = (0, 1), (2, 3)


def facts(bag: Bag) -> dict:
    """The facts of ``ros2 bag info``, as a dict (the --json output): topics, and the
    services whose events were recorded apart from them."""
    meta = bag.metadata or {}
    dur = bag.duration_ns * 1e-9
    ordered = sorted(bag.topics.values(), key=lambda t: t.name)
    return {
        "path": str(bag.path),
        "files": [str(f.name) for f in bag.files],
        "metadata_version": meta.get("version"),
        "storage_identifier": "mcap",
        "message_count": bag.message_count,
        "duration_s": dur,
        "start_ns": bag.start_ns,
        "end_ns": bag.end_ns,
        "start": _iso(bag.start_ns),
        "end": _iso(bag.end_ns),
        "custom_data": meta.get("custom_data") or {},
        # Files without an MCAP footer: a recorder that was killed (other readers, the
        # mcap CLI and rosbags, refuse them); everything up to readable_bytes was read.
        "unfinished_files": [
            {"file": c.path.name, "readable_bytes": c.good_bytes,
             "size_bytes": c.path.stat().st_size}
            for c in bag.contents if not c.complete],
        "topics": [
            {
                "name": t.name, "type": t.type, "count": t.count,
                "rate_hz": (t.count - 1) / dur if dur > 0 and t.count > 1 else 0.0,
                "serialization_format": t.serialization_format,
                "offered_qos_profiles": qos_yaml(t.offered_qos),
            }
            for t in ordered if not t.name.endswith(SERVICE_EVENT_SUFFIX)
        ],
        "services": [_service(bag, t) for t in ordered
                     if t.name.endswith(SERVICE_EVENT_SUFFIX)],
    }


def _service(bag: Bag, t) -> dict:
    """A recorded service: its name and type, and its events by kind."""
    kinds = [m.data[4] if len(m.data) > 4 else None for m in bag.messages({t.name})]
    return {"name": t.name.removesuffix(SERVICE_EVENT_SUFFIX),
            "type": t.type.removesuffix("_Event"), "events": t.count,
            "requests": sum(k in REQUEST_EVENTS for k in kinds),
            "responses": sum(k in RESPONSE_EVENTS for k in kinds),
            "serialization_format": t.serialization_format}


def _row(kind: str, data: bytes) -> tuple[int, float, float] | None:
    """(stamp, x, y) of a recorded message: a servo command's or state's two
    positions, or a point's x and y; None for one that does not name both servos."""
    if kind in ("servo/command", "servo/state"):
        m = cdr.read_joint_state(data)
        return (m.stamp_ns, *m.positions[:2]) if len(m.positions) >= 2 else None
    m = cdr.read_stamped3(data)
    return m.stamp_ns, m.x, m.y


def _read_rows(bag: Bag, names: dict[str, str]) -> dict[str, list]:
    """{kind: [(stamp, x, y), …]} of the topics ``names`` gives for each kind."""
    rows: dict[str, list] = {k: [] for k in names}
    wanted = {v: k for k, v in names.items()}
    for m in bag.messages(set(wanted)):
        kind = wanted[m.topic]
        try:
            row = _row(kind, m.data)
        except cdr.CdrError as exc:
            raise BagError(f"{m.topic} at log time {m.log_time_ns} ns: {exc}") from None
        if row is not None:
            rows[kind].append(row)
    return rows


def _custom_number(bag: Bag, key: str, kind: type):
    """custom_data[key] as ``kind``, None when absent; a value that is not one is a
    BagError naming the bag and the key."""
    custom = (bag.metadata or {}).get("custom_data") or {}
    if key not in custom:
        return None
    try:
        return kind(custom[key])
    except (TypeError, ValueError):
        raise BagError(f"{bag.path}: custom_data {key} = {custom[key]!r} in metadata.yaml "
                       f"is not a{'n integer' if kind is int else ' number'}") from None


def run_series(bag: Bag, namespace: str = "/") -> metrics_mod.RunSeries | None:
    """The run's series from a ballplate bag, or None if the topics are not there."""
    ns = namespace.rstrip("/") + "/"
    names = {k: ns + k for k in ("ball/position", "reference", "servo/command")}
    if not all(n in bag.topics for n in names.values()):
        return None
    # The true ball: simulated runs only; servo/state: where it was recorded.
    for optional in ("ball/true_position", "servo/state"):
        if ns + optional in bag.topics:
            names[optional] = ns + optional
    rows = _read_rows(bag, names)
    # t = 0 is the run's start where the runner noted it, else the bag's first
    # measurement, whatever its clock (sim time from 0, a recorder started mid-run,
    # the wall clock of a rig): the transient counts from it.
    start_ns = _custom_number(bag, KEY_START, int)
    length_s = _custom_number(bag, KEY_DURATION, float)
    first = min((x[0] for x in rows["ball/position"]), default=0)
    origin_ns = first if start_ns is None else start_ns
    end_ns = None if length_s is None else origin_ns + round(length_s * 1e9)
    # One row per stamp, inside the run (the graph goes on a little while it stops,
    # and a rig's graph runs before its reference starts).
    rows = {k: sorted({x for x in r if (end_ns is None or x[0] <= end_ns)
                       and (start_ns is None or x[0] >= start_ns)})
            for k, r in rows.items()}

    def arr(r):
        if not r:
            return np.zeros(0), np.zeros((0, 2))
        stamps = np.array([x[0] for x in r], dtype=np.int64)
        return (stamps - origin_ns) * 1e-9, np.array([x[1:3] for x in r], dtype=float)

    tm, y = arr(rows["ball/position"])
    tr, ym = arr(rows["reference"])
    tc, u = arr(rows["servo/command"])
    tt, yt = arr(rows.get("ball/true_position", []))
    ts, us = arr(rows.get("servo/state", []))
    h = _custom_number(bag, KEY_H, float)
    if h is None:
        h = float(np.median(np.diff(tr))) if tr.size > 1 else 0.0
    if end_ns is not None:
        duration = (end_ns - origin_ns) * 1e-9
    else:
        duration = float(max(tm.max(initial=0), tr.max(initial=0)))
    u_limit = _custom_number(bag, KEY_U_LIMIT, float)
    return metrics_mod.RunSeries(tm, y, tr, ym, tc, u, h, duration,
                                 math.inf if u_limit is None else u_limit, tt, yt,
                                 origin_ns=origin_ns, t_state=ts, u_state=us)


def report(bag: Bag, transient_s: float, namespace: str = "/"):
    """(facts, series, metrics or None, reason); metrics only for a ballplate bag."""
    out = facts(bag)
    series = run_series(bag, namespace)
    if series is None:
        return out, None, None, "not a ballplate run (ball/position, reference, servo/command)"
    try:
        m = metrics_mod.compute(series, transient_s=transient_s)
    except ValueError as exc:
        return out, series, None, str(exc)
    d = m.as_dict()
    origin = ("the run's start" if _custom_number(bag, KEY_START, int) is not None
              else "the first measurement")
    out["metrics"] = {"transient_s": transient_s, "duration_s": series.duration_s,
                      "origin_ns": series.origin_ns, "origin": origin, **d}
    return out, series, m, None


def default_plot_path(bag_path: Path) -> Path:
    """Beside the bag, named after it: inspect writes nothing into a bag."""
    bag_path = Path(bag_path).resolve()
    return bag_path.with_suffix(".png") if bag_path.is_file() else (
        bag_path.parent / f"{bag_path.name}.png")


def print_unfinished(f: dict) -> None:
    """What a bag whose recorder did not finish lacks, and the way to mend it."""
    for u in f["unfinished_files"]:
        print(f"UNFINISHED: {u['file']} has no MCAP footer: its recorder did not close it "
              f"(killed?). Readable data ends at byte {u['readable_bytes']} of "
              f"{u['size_bytes']}; other readers refuse the file.")
    if f["unfinished_files"]:
        print(f"  `ros2 run ballplate_bag inspect --repair {f['path']}` rewrites it as a "
              "bag every reader opens.")


def print_facts(f: dict) -> None:
    print_unfinished(f)
    print(f"Files:             {', '.join(f['files'])}")
    print(f"Bag size:          {f.get('size_bytes', 0):,} B")
    print("Storage id:        mcap")
    print(f"Metadata version:  {f['metadata_version'] or 'none (bare MCAP)'}")
    print(f"Duration:          {f['duration_s']:.9f} s")
    print(f"Start:             {f['start']} ({f['start_ns']})")
    print(f"End:               {f['end']} ({f['end_ns']})")
    print(f"Messages:          {f['message_count']}")
    print("Topic information:")
    width = max((len(t["name"]) for t in f["topics"]), default=0)
    for t in f["topics"]:
        print(f"  {t['name']:<{width}}  {t['type']:<36} count {t['count']:>8}  "
              f"{t['rate_hz']:8.2f} Hz  {t['serialization_format']}")
    print(f"Services:          {len(f['services'])}")
    if f["services"]:
        print("Service information:")
    width = max((len(v["name"]) for v in f["services"]), default=0)
    for v in f["services"]:
        print(f"  {v['name']:<{width}}  {v['type']:<36} requests {v['requests']:>6}  "
              f"responses {v['responses']:>6}  {v['serialization_format']}")
    m = f.get("metrics")
    if m:
        sat = m["saturation_share"]
        print(f"Tracking (after {m['transient_s']:g} s of {m['duration_s']:.1f} s from "
              f"{m['origin']}, {_iso(m['origin_ns'])}; {m['samples_used']} of "
              f"{m['samples']} samples, {m['unmatched_samples']} without a reference left "
              "out):")
        print(f"  RMS error        {m['rms_error_mm']:.4f} mm  (x {m['rms_error_mm_x']:.4f}, "
              f"y {m['rms_error_mm_y']:.4f})")
        print(f"  max error        {m['max_error_mm']:.4f} mm")
        if m.get("true_rms_error_mm") is not None:
            print(f"  true ball: RMS   {m['true_rms_error_mm']:.4f} mm, max "
                  f"{m['true_max_error_mm']:.4f} mm  (ball/true_position)")
        print(f"  saturation       {metrics_mod.saturation_text(sat)}")
        print(f"  command jitter   {m['command_jitter_mrad']:.2f} mrad")
        print(f"  lost contact     {m['lost_contact_s']:.3f} s")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="inspect", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", type=Path, help="bag directory or .mcap file")
    p.add_argument("--json", action="store_true", help="print the facts as JSON")
    p.add_argument("--repair", action="store_true",
                   help="rewrite a bag a killed recorder left as a valid one")
    p.add_argument("--plot", type=Path, default=None,
                   help="where to write the plot (default: beside the bag, run1/ → run1.png, "
                        "x.mcap → x.png; never inside it)")
    p.add_argument("--no-plot", action="store_true", help="write no plot")
    p.add_argument("--transient", type=float, default=5.0,
                   help="seconds excluded from the metrics (default 5)")
    p.add_argument("--namespace", default="/", help="namespace of the rig's topics")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        if args.repair:
            kept, notes = repair(args.bag)
            for n in notes:
                print(f"inspect: {n}", flush=True)
            print(f"inspect: repaired {args.bag}: kept {kept} messages")
        bag = open_bag(args.bag)
        out, series, m, reason = report(bag, args.transient, args.namespace)
    except BagError as exc:
        print(f"inspect: {exc}", file=sys.stderr)
        return 2
    out["size_bytes"] = sum(f.stat().st_size for f in bag.files)
    if m is not None and not args.no_plot:
        from ballplate_studies.plots import plot_run

        path = args.plot or default_plot_path(args.bag)
        title = ((bag.metadata or {}).get("custom_data") or {}).get(KEY_TITLE, str(args.bag))
        plot_run(series, m, title, path)
        out["plot"] = str(path)
    elif reason:
        out["no_metrics_because"] = reason
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print_facts(out)
        if "plot" in out:
            print(f"Plot:              {out['plot']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
