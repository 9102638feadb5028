"""The viewer's layout, built in code so a recording opens ready to read: sensing on the left,
belief and information gain in the middle, the decision and episode logs on the right."""

from __future__ import annotations

import rerun.blueprint as rrb

SOUND_ACTIONS = ("hit", "shake")


def blueprint(n_views: int = 4, sound_actions=SOUND_ACTIONS, trace_action: str = "grasp"):
    cameras = rrb.Grid(*[rrb.Spatial2DView(origin=f"camera/look/view{i}", name=f"camera {i}")
                         for i in range(n_views)], name="Camera (look)")
    sound = rrb.Tabs(*[v for a in sound_actions for v in (
        rrb.Spatial2DView(origin=f"sensors/{a}/waveform", name=f"{a}: waveform"),
        rrb.Spatial2DView(origin=f"sensors/{a}/spectrogram", name=f"{a}: spectrogram"))],
        name="Sound")
    sensing = rrb.Vertical(
        cameras, sound,
        rrb.Spatial2DView(origin=f"sensors/{trace_action}", name=f"{trace_action}: traces"),
        rrb.BarChartView(origin="features", name="Bags of features"),
        row_shares=[3, 2, 2, 2])
    belief = rrb.Vertical(
        rrb.Horizontal(
            rrb.BarChartView(origin="belief/posterior", name="Category posterior"),
            rrb.TextDocumentView(origin="belief/named", name="Posterior by category"),
            column_shares=[3, 2]),
        rrb.TimeSeriesView(origin="belief/category", name="Posterior per category"),
        rrb.TimeSeriesView(origin="belief", contents=["+ belief/map_probability",
                                                      "+ belief/entropy"],
                           name="MAP probability, entropy"),
        rrb.TimeSeriesView(origin="planner/gain", name="Information gain per action (±2 se)"),
        rrb.TimeSeriesView(origin="planner/remaining",
                           name="Expected remaining divergence (±2 se)"),
        rrb.BarChartView(origin="planner/gains", name="IG of the candidates"),
        row_shares=[3, 2, 2, 2, 2, 2])
    logs = rrb.Vertical(
        rrb.TextLogView(origin="log/decisions", name="Decisions"),
        rrb.TextLogView(origin="log/episodes", name="Episodes"),
        rrb.TimeSeriesView(origin="episode", name="Episode boundaries"),
        row_shares=[4, 2, 1])
    return rrb.Blueprint(rrb.Horizontal(sensing, belief, logs, column_shares=[3, 3, 2]),
                         rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(timeline="run_step", state="expanded"))
