"""The Foxglove layout of the live view, built with the SDK's layout types; no rclpy.

``python -m ballplate_live.layout`` writes ``config/foxglove/ballplate.json``, the file
the README says to import (installed as ``share/ballplate_live/layouts/ballplate.json``);
tests check that the shipped and the installed file are what this module builds and
that it asks only for topics the live node serves.

The panels name topics by their fully qualified names in the root namespace, as both
the live node and ``foxglove_bridge`` serve them; a rig in a namespace of its own
(``__ns:=/plate2``) needs its prefix on each path.
"""

from __future__ import annotations

import sys
from pathlib import Path

import foxglove.layouts as fl

from ballplate_common import topics

# src/ballplate_live/ballplate_live/layout.py → the repository's config/.
LAYOUT_FILE = Path(__file__).resolve().parents[3] / "config" / "foxglove" / "ballplate.json"


def _root(name: str) -> str:
    """A relative topic of the contract in the root namespace."""
    return f"/{name}"


def _plot(title: str, y_label: str, series: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label) for path, label in series],
        show_legend=True, y_axis_label=y_label, following_view_width=10.0))


def _scene() -> fl.ThreeDeePanel:
    # The camera follows the plate's centre, not its tilt. Without /tf (the pip
    # install) `plate` is the only frame and the markers carry the tilt; with it the
    # scene's root is `world` and /tf tilts `plate` (ballplate_common.markers).
    return fl.ThreeDeePanel(title="plate and ball", config=fl.ThreeDeeConfig(
        follow_tf=topics.FRAME_ID, follow_mode="follow-position",
        topics={_root(topics.PLATE_MARKERS): fl.BaseRendererRosMarkerTopicSettings(
            visible=True)}))


def _plots() -> list[fl.PlotPanel]:
    error, command = _root(topics.CONTROLLER_ERROR), _root(topics.SERVO_COMMAND)
    state, ball, ref = (_root(topics.SERVO_STATE), _root(topics.BALL_POSITION),
                        _root(topics.REFERENCE))
    return [
        _plot("tracking error e = y − y_m", "m",
              [(f"{error}.vector.x", "e_x"), (f"{error}.vector.y", "e_y")]),
        _plot("ball and reference", "m",
              [(f"{ball}.point.x", "y_x"), (f"{ref}.point.x", "y_m,x"),
               (f"{ball}.point.y", "y_y"), (f"{ref}.point.y", "y_m,y")]),
        _plot("servo angles", "rad",
              [(f"{command}.position[0]", "command x"), (f"{command}.position[1]", "command y"),
               (f"{state}.position[0]", "applied x"), (f"{state}.position[1]", "applied y")]),
    ]


def layout() -> fl.Layout:
    """The 3D scene and the parameters on the left, the plots and the diagnostics on
    the right."""
    left = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=_scene()),
        fl.SplitItem(content=fl.ParametersPanel(title="parameters")),
    ])
    right = fl.SplitContainer(direction="column", items=[
        *(fl.SplitItem(content=p) for p in _plots()),
        fl.SplitItem(content=fl.DiagnosticsSummaryPanel(
            title="diagnostics", config=fl.DiagnosticsSummaryConfig(
                topic_to_render=topics.DIAGNOSTICS))),
    ])
    # SplitContainer's default direction is a row, SplitItem's proportion 1.
    return fl.Layout(content=fl.SplitContainer(items=[
        fl.SplitItem(content=left), fl.SplitItem(content=right)]))


def layout_json() -> str:
    return layout().to_json() + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write the layout file (or the path given) and say where."""
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else LAYOUT_FILE
    out.write_text(layout_json())
    print(f"layout: wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
