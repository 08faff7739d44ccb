"""How the shore's recordings are laid out in the rerun viewer: the blueprint each recorder
sends with its recording (so `rerun out/demo/recording.rrd` opens arranged, not as rerun's
guess). The entity paths are the recorders' (``recorder.py``)."""

from __future__ import annotations

import rerun.blueprint as rrb


def swarm_views() -> rrb.Horizontal:
    """The swarm map from what vehicles report, request counts, batteries, the request log."""
    return rrb.Horizontal(
        rrb.Spatial2DView(origin="/swarm/map", name="swarm map (east, north m)"),
        rrb.Vertical(
            rrb.TimeSeriesView(
                origin="/swarm/requests",
                contents=["$origin/open", "$origin/active", "$origin/served"],
                name="requests",
            ),
            rrb.TimeSeriesView(origin="/swarm/battery", name="aMussel batteries (SoC)"),
            rrb.TextLogView(origin="/swarm/requests/log", name="request log"),
        ),
        column_shares=[3, 2],
    )


def swarm_map() -> rrb.Blueprint:
    return rrb.Blueprint(swarm_views(), collapse_panels=True)


def replay() -> rrb.Blueprint:
    """``swarmdock replay --rrd``: the video upright with both detectors' boxes, the track and
    the truth on it; ex and ey of each over the frames; the figures against the truth."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(
                origin="/camera/image", name="video (upright): hue, nn boxes; track, truth"
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(
                    origin="/image_coords",
                    contents=["$origin/*/ex"],
                    name="ex (normalised): hue, nn, track, truth",
                ),
                rrb.TimeSeriesView(
                    origin="/image_coords",
                    contents=["$origin/*/ey"],
                    name="ey (normalised): hue, nn, track, truth",
                ),
                rrb.TextDocumentView(origin="/replay/figures", name="figures against the truth"),
                row_shares=[2, 2, 1],
            ),
            column_shares=[1, 1],
        ),
        collapse_panels=True,
    )


def vehicle() -> rrb.Blueprint:
    """One aPad's docking (camera, the target's offset from each detector and the track
    overlaid, speed references, the docking phase as a state timeline and its log, a table of
    the docks with their plots, batteries, the services' health), the swarm on a tab."""
    docking = rrb.Horizontal(
        rrb.Vertical(
            rrb.Spatial2DView(origin="/camera/image", name="camera (upright, detections)"),
            rrb.TimeSeriesView(
                origin="/image_coords", name="target offset: hue, nn, track (normalised)"
            ),
        ),
        rrb.Vertical(
            rrb.Spatial2DView(origin="/map", name="vehicle map (east, north m)"),
            rrb.TimeSeriesView(origin="/cmd", name="speed references"),
            rrb.StateTimelineView(origin="/docking/phase", name="docking phase"),
            rrb.TextLogView(origin="/docking/log", name="docking phases and events"),
            row_shares=[3, 2, 1, 2],
        ),
        rrb.Vertical(
            rrb.TextDocumentView(origin="/docks/table", name="docks: latch, aMussel, energy"),
            rrb.TimeSeriesView(
                origin="/docks", contents=["$origin/*/charging"], name="docks charging"
            ),
            rrb.TimeSeriesView(
                origin="/docks", contents=["$origin/*/energy_wh"], name="energy per dock (Wh)"
            ),
            rrb.TimeSeriesView(origin="/amussels", name="aMussel batteries (SoC)"),
            rrb.TextDocumentView(
                origin="/health/services", name="services: alive, state, rejected"
            ),
            rrb.TextLogView(origin="/health/events", name="services up / down"),
        ),
        column_shares=[3, 3, 2],
    )
    return rrb.Blueprint(rrb.Tabs(docking, swarm_views(), active_tab=0), collapse_panels=True)
