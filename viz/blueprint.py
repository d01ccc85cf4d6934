"""The default viewer layout of a recording (rerun.blueprint), so a file opens laid out.

    ┌──────────────────────────────┬──────────────────────┐
    │ arena (3D)                   │ attention graph (tab │
    │   robots, trails, sensing,   │   per learner)       │
    │   shots, kills, attention    ├──────────────────────┤
    │                              │ attention matrix     │
    ├───────────────┬──────────────┤   (tab per learner)  │
    │ health plot   │ return/value ├──────────────────────┤
    │               │ plot         │ events | info        │
    └───────────────┴──────────────┴──────────────────────┘
"""

from __future__ import annotations

import rerun.blueprint as rrb
import rerun.blueprint.archetypes as rrba

from viz.scene import SceneInfo


def default_blueprint(scene: SceneInfo, attention: bool, value: bool) -> rrb.Blueprint:
    """The layout for a recording of ``scene``; graph and matrix panes only when ``attention``."""
    span = max(scene.width, scene.height)
    hidden, shown = rrb.EntityBehavior(visible=False), rrb.EntityBehavior(visible=True)
    # off by default, one click away in the blueprint panel: the 3D attention lines of all learners but L0
    overrides = {"/world/attention": hidden, "/world/attention/L0": shown} if attention else None
    arena = rrb.Spatial3DView(
        origin="/world", name="arena",
        eye_controls=rrb.EyeControls3D(position=[0.0, -0.62 * span, 0.78 * span], look_target=[0.0, -0.04 * span, 0.0],
                                       eye_up=[0.0, 0.0, 1.0]),
        line_grid=rrb.LineGrid3D(visible=False),
        overrides=overrides,
    )
    plots = rrb.Horizontal(
        rrb.TimeSeriesView(origin="/plots/health", name="team health (fraction)"),
        rrb.TimeSeriesView(origin="/plots/return", name="return, reward" + (", critic value" if value else "")),
    )
    left = rrb.Vertical(arena, plots, row_shares=[3, 1])
    logs = rrb.Tabs(rrb.TextLogView(origin="/events", name="events"),
                    rrb.TextDocumentView(origin="/info", name="info"),
                    *([rrb.TextDocumentView(origin="/attention/legend", name="node legend")] if attention else []))
    if attention:
        N = scene.num_agents
        no_forces = dict(
            force_link=rrba.ForceLink(enabled=False), force_many_body=rrba.ForceManyBody(enabled=False),
            force_position=rrba.ForcePosition(enabled=False), force_collision_radius=rrba.ForceCollisionRadius(enabled=False),
            force_center=rrba.ForceCenter(enabled=False),
        )
        graphs = rrb.Tabs(*[rrb.GraphView(origin=f"/attention/L{i}/graph", name=f"L{i} attention graph", **no_forces)
                            for i in range(N)])
        mats = rrb.Tabs(*[rrb.TensorView(origin=f"/attention/L{i}/matrix", name=f"L{i} attention matrix",
                                         scalar_mapping=rrb.TensorScalarMapping(colormap="viridis"))
                          for i in range(N)])
        right = rrb.Vertical(graphs, mats, logs, row_shares=[5, 4, 2])
    else:
        right = rrb.Vertical(logs)
    layout = rrb.Horizontal(left, right, column_shares=[3, 2])
    return rrb.Blueprint(
        layout,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="step", fps=1.0 / scene.control_dt),
        auto_layout=False, auto_views=False,
    )
