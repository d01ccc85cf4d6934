"""Writing buffered episodes to one `.rrd`, in bulk (`send_columns`), atomically.

Entity layout (``{name}`` is ``L0..`` for learners, ``O0..`` for opponents):

=================================  ==============================================================
``world/arena/{floor,walls,...}``  static floor, walls, obstacles (boxes and cylinders)
``world/robots/{name}``            `Transform3D` pose, one row per state (x, y, z, yaw quaternion)
``world/robots/{name}/chassis``    the chassis cylinder, coloured by team, labelled with unit and health; rows on change
``world/robots/{name}/heading``    an arrow along the robot's x axis
``world/trails``                   the path each robot drove this episode (a strip per robot, a point every ``trail_stride``)
``world/sensing/fov/{name}``       field-of-view wedge and sight circle in the robot's frame
                                   (`CoordinateFrame`); toggle all sensing with ``world/sensing``
``world/landmarks``                spread tasks: landmark discs of the cover radius (``LM0..``), green while covered
``world/sensing/lines/learners``   learner → each robot and landmark it senses (its ``entity_mask``), per state
``world/engagements/shots/{team}`` an arrow shooter → target on the step a shot or heal happens
``world/engagements/kills``        a marker where a robot was destroyed, on that step
``world/attention/L{i}``           learner i → each sensed entity; width and colour = weight
``attention/L{i}/graph``           `GraphNodes` (at arena positions, y up, in cm) + `GraphEdges`
``attention/L{i}/matrix``          the full (M+1)×(M+1) attention matrix (`Tensor`, from × to)
``attention/legend``               which robot or landmark each attention node is
``plots/health/*``                 team health fraction; ``plots/return/*`` reward, return, value
``events``                         text log: episode starts and ends, kills
``info``                           what was recorded (task, policy, episodes)
=================================  ==============================================================

Timelines: ``step`` (env steps, continuing across the episodes of a file; episode k starts where
k-1 ended, plus one) and ``time`` (``step × control_dt``).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from hgap_mj.atomic import atomic_path
from viz.blueprint import default_blueprint
from viz.columns import bulk_columns, rgba, segments3d, strips3d, take_strings, tensors, utf8_pairs
from viz.episode import Episode, node_positions, sensed_nodes, team_health_fraction
from viz.scene import (
    CHASSIS_HALF_HEIGHT, CHASSIS_Z, FLOOR_COLOR, HEAL_COLOR, KILL_COLOR, LANDMARK_COLORS, OBSTACLE_COLOR, SENSOR_Z,
    SHOT_COLORS,
    TEAM_COLORS, WALL_COLOR, WRECK_COLOR, SceneInfo, chassis_radius, circle, colormap, wall_boxes, wedge,
)

APPLICATION_ID = "hgap_mj"
GRAPH_SCALE = 100.0
"""Graph-view units per metre (node positions in cm keep node radii and labels readable)."""


class RecordingError(ValueError):
    """A recording cannot be written where or how it was asked; the message says why."""


def check_output_path(path: str | os.PathLike) -> Path:
    """Checks that ``path`` can take a recording: a ``.rrd`` name in an existing, writable folder.

    Raises:
        RecordingError: naming the problem.
    """
    p = Path(path)
    if p.suffix != ".rrd":
        raise RecordingError(f"out={str(p)!r}: a recording must be a .rrd file (e.g. out=episode.rrd)")
    if p.is_dir():
        raise RecordingError(f"out={str(p)!r} is a directory; give a file name, e.g. out={p / 'episode.rrd'}")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise RecordingError(f"out={str(p)!r}: folder {str(parent)!r} does not exist; create it first or choose another path")
    if not os.access(parent, os.W_OK):
        raise RecordingError(f"out={str(p)!r}: folder {str(parent)!r} is not writable")
    return p


def write_recording(path: str | os.PathLike, scene: SceneInfo, episodes: Sequence[Episode], *, title: str = "",
                    description: str = "", trail_stride: int = 5, edge_min: float = 0.05,
                    blueprint: bool = True) -> Path:
    """Writes ``episodes`` of ``scene`` to ``path`` (a `.rrd`) atomically and returns the path.

    Args:
        path: the `.rrd` to write (its folder must exist).
        scene: arena geometry, teams and slots (`SceneInfo.from_env`).
        episodes: the buffered episodes (`EpisodeRecorder.episodes`).
        title: the recording's name in the viewer.
        description: markdown shown in the ``info`` pane.
        trail_stride: one trail point every this many steps (0: no trails).
        edge_min: attention-graph edges are drawn for weights >= this.
        blueprint: embed the default layout.

    Raises:
        RecordingError: bad path, or no episodes.
    """
    out = check_output_path(path)
    if not episodes:
        raise RecordingError("nothing to record: no episodes")
    attention = any(e.attention is not None for e in episodes)
    value = any(e.value is not None for e in episodes)
    bp = default_blueprint(scene, attention, value) if blueprint else None
    with atomic_path(out) as tmp:
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        prev_strict = rr.strict_mode()
        rr.set_strict_mode(True)  # a logging error must fail the write, not become a warning in a half-written file
        try:
            rec.save(tmp, default_blueprint=bp)
            if title:
                rec.send_recording_name(title)
            _log_static(rec, scene, attention)
            start = 0
            for ep in episodes:
                _log_episode(rec, scene, ep, start, trail_stride, edge_min)
                start += ep.length + 1
            rec.log("info", rr.TextDocument(_info_markdown(scene, episodes, description), media_type="text/markdown"),
                    static=True)
            rec.flush()
        finally:
            rr.set_strict_mode(prev_strict)
            rec.disconnect()
    return out


# ------------------------------------------------------------------------------------ static
def _log_static(rec: rr.RecordingStream, scene: SceneInfo, attention: bool) -> None:
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    w, h = scene.width, scene.height
    rec.log("world/arena/floor", rr.Boxes3D(centers=[[0, 0, -0.005]], half_sizes=[[w / 2, h / 2, 0.005]],
                                            colors=FLOOR_COLOR, fill_mode="solid"), static=True)
    centers, halves = wall_boxes(w, h)
    rec.log("world/arena/walls", rr.Boxes3D(centers=centers, half_sizes=halves, colors=WALL_COLOR, fill_mode="solid"),
            static=True)
    boxes = [o for o in scene.obstacles if o.kind == "box"]
    cyls = [o for o in scene.obstacles if o.kind == "cylinder"]
    if boxes:
        rec.log("world/arena/obstacles/boxes", rr.Boxes3D(
            centers=[[o.x, o.y, o.height / 2] for o in boxes], half_sizes=[[*o.size, o.height / 2] for o in boxes],
            rotation_axis_angles=[rr.RotationAxisAngle(axis=[0, 0, 1], radians=o.yaw) for o in boxes],
            colors=OBSTACLE_COLOR, fill_mode="solid"), static=True)
    if cyls:
        rec.log("world/arena/obstacles/cylinders", rr.Cylinders3D(
            centers=[[o.x, o.y, o.height / 2] for o in cyls], radii=[o.size[0] for o in cyls],
            lengths=[o.height for o in cyls], colors=OBSTACLE_COLOR, fill_mode="solid"), static=True)
    names = scene.names
    for i, name in enumerate(names):
        color = TEAM_COLORS[scene.team[i]]
        rec.log(f"world/sensing/fov/{name}", rr.CoordinateFrame(f"tf#/world/robots/{name}"),
                rr.LineStrips3D.from_fields(colors=rgba([[*color[:3], 130], [*color[:3], 35]]), radii=[0.005, 0.0025]),
                static=True)
    trail_colors = np.concatenate([TEAM_COLORS[scene.team][:, :3], np.full((len(names), 1), 200)], axis=1)
    rec.log("world/trails", rr.LineStrips3D.from_fields(colors=rgba(trail_colors), radii=0.01), static=True)
    rec.log("world/sensing/lines/learners", rr.LineStrips3D.from_fields(
        colors=[*TEAM_COLORS[0][:3], 90], radii=0.0035), static=True)
    for t, team in enumerate(("learners", "opponents")):
        rec.log(f"plots/health/{team}", rr.SeriesLines(colors=TEAM_COLORS[t][:3], names=f"{team} health"), static=True)
        rec.log(f"plots/alive/{team}", rr.SeriesLines(colors=TEAM_COLORS[t][:3], names=f"{team} alive"), static=True)
    for team in ("learners", "opponents"):
        rec.log(f"world/engagements/shots/{team}", rr.Arrows3D.from_fields(radii=0.014), static=True)
    rec.log("world/engagements/kills", rr.Points3D.from_fields(colors=KILL_COLOR, radii=0.07, show_labels=True),
            static=True)
    rec.log("plots/return/return", rr.SeriesLines(colors=[30, 30, 30], names="return"), static=True)
    rec.log("plots/return/reward", rr.SeriesLines(colors=[160, 160, 160], names="reward"), static=True)
    rec.log("plots/return/value", rr.SeriesLines(colors=[156, 39, 176], names="critic value"), static=True)
    if attention:
        lines = ["Attention nodes of each learner: node 0 is the learner itself, node j+1 its entity slot j "
                 "(allies, then enemies, then landmarks).", ""]
        node_names = scene.node_names
        for i in range(scene.num_agents):
            nodes = ", ".join(f"{k}={node_names[r]}" for k, r in enumerate(scene.node_robots(i)))
            lines.append(f"* **L{i}**: {nodes}")
        rec.log("attention/legend", rr.TextDocument("\n".join(lines), media_type="text/markdown"), static=True)
        for i in range(scene.num_agents):
            rec.log(f"attention/L{i}/graph", rr.GraphEdges.from_fields(graph_type="directed"), static=True)


# ----------------------------------------------------------------------------------- episode
def _times(steps: np.ndarray, dt: float) -> list[rr.TimeColumn]:
    steps = np.asarray(steps, dtype=np.int64)
    return [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("time", duration=steps.astype(np.float64) * dt)]


def _at(rec: rr.RecordingStream, step: int, dt: float) -> None:
    rec.set_time("step", sequence=int(step))
    rec.set_time("time", duration=float(step) * dt)


def _trail_index(S: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat state indices and per-state counts of trails: states 0, s, 2s, ... up to t, then t itself."""
    t = np.arange(S)
    mult = t // stride + 1  # multiples of stride in [0, t]
    counts = mult + (t % stride != 0)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    owner = np.repeat(t, counts)
    local = np.arange(counts.sum()) - np.repeat(starts, counts)
    idx = np.where(local < np.repeat(mult, counts), local * stride, owner)
    return idx, counts


def _log_episode(rec: rr.RecordingStream, scene: SceneInfo, ep: Episode, start: int, trail_stride: int,
                 edge_min: float) -> None:
    dt, N, R = scene.control_dt, scene.num_agents, scene.num_robots
    S = ep.poses.shape[0]
    steps = start + np.arange(S)
    times = _times(steps, dt)
    names = np.array(scene.names)
    team = scene.team
    xy = ep.poses[..., :2]
    z = ep.heights
    radii = np.array([chassis_radius(u) for u in ep.units])
    ret = np.cumsum(ep.reward)

    _at(rec, start, dt)
    rec.log("events", rr.TextLog(f"episode {ep.index} starts at step {start}"
                                 + (f" (reset seed {ep.seed})" if ep.seed is not None else ""), level="INFO"))

    # ---- robots: pose per state; chassis shape per episode; colour and label when they change
    half = ep.poses[..., 2] / 2
    quat = np.stack([np.zeros_like(half), np.zeros_like(half), np.sin(half), np.cos(half)], axis=-1)
    trans = np.concatenate([xy, z[..., None]], axis=-1)
    changed = np.ones((S, R), dtype=bool)
    changed[1:] = (ep.health[1:] != ep.health[:-1]) | (ep.alive[1:] != ep.alive[:-1])
    for i, name in enumerate(names):
        rec.send_columns(f"world/robots/{name}", indexes=times,
                         columns=rr.Transform3D.columns(translation=trans[:, i].astype(np.float32),
                                                        quaternion=quat[:, i].astype(np.float32)))
        r = radii[i]
        rec.log(f"world/robots/{name}/heading", rr.Arrows3D(
            origins=[[0, 0, CHASSIS_Z + CHASSIS_HALF_HEIGHT + 0.005]], vectors=[[r + 0.06, 0, 0]],
            colors=[255, 255, 255, 255], radii=0.012))
        rows = np.flatnonzero(changed[:, i])
        n = len(rows)
        unit, mh = ep.units[i], ep.max_health[i]
        labels = [f"{name} {unit} {ep.health[t, i]:.0f}/{mh:.0f}" if ep.alive[t, i] else f"{name} {unit} wreck"
                  for t in rows]
        colors = np.where(ep.alive[rows, i][:, None], TEAM_COLORS[team[i]], WRECK_COLOR)
        rec.send_columns(f"world/robots/{name}/chassis", indexes=_times(steps[rows], dt),
                         columns=rr.Cylinders3D.columns(
                             lengths=np.full(n, 2 * CHASSIS_HALF_HEIGHT, dtype=np.float32),
                             radii=np.full(n, r, dtype=np.float32),
                             centers=np.tile(np.array([[0, 0, CHASSIS_Z]], dtype=np.float32), (n, 1)),
                             colors=rgba(colors), labels=labels, show_labels=np.ones(n, dtype=bool),
                             fill_mode=["solid"] * n))

        # ---- sensing shapes in the robot's frame (FOV wedge, sight circle): at the start, removed when it dies
        died = np.flatnonzero(~ep.alive[:, i])
        rows = [0] + ([int(died[0])] if died.size and died[0] > 0 else [])
        shapes = [wedge(ep.sight[i], ep.fov[i], 0.012 - CHASSIS_Z), circle(ep.sight[i], 0.012 - CHASSIS_Z)]
        first = 2 if ep.alive[0, i] and not (team[i] == 1 and scene.opponent_full_info) else 0
        col = bulk_columns(rr.LineStrips3D, strips=strips3d(np.concatenate(shapes[:first] or [np.zeros((0, 3))]),
                                                      np.array([len(x) for x in shapes[:first]], dtype=int)))
        rec.send_columns(f"world/sensing/fov/{name}", indexes=_times(steps[rows], dt),
                         columns=col.partition([first] + [0] * (len(rows) - 1)))

    # ---- trails: one strip per robot per state, in robot order (colours are per instance, static)
    if trail_stride > 0:
        idx, counts = _trail_index(S, trail_stride)  # flat state indices, t-major; counts (S,) points per strip
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        owner = np.repeat(np.arange(S), counts * R)  # row of each output point
        o = np.arange(len(owner)) - np.repeat(starts * R, counts * R)  # offset within the row's R strips
        c = counts[owner]
        robot, p = o // c, np.repeat(starts, counts * R) + o % c
        pts = np.concatenate([xy[idx[p], robot], np.full((len(p), 1), 0.012)], axis=1)
        rec.send_columns("world/trails", indexes=times, columns=bulk_columns(
            rr.LineStrips3D, strips=strips3d(pts, np.repeat(counts, R))).partition(np.full(S, R)))

    eye = np.concatenate([xy, (z + SENSOR_Z)[..., None]], axis=-1)  # (S, R, 3) sight origins
    landmark_xy = node_positions(ep)[:, R:]  # (S, L, 2)
    eye = np.concatenate([eye, np.concatenate([landmark_xy, np.full((*landmark_xy.shape[:2], 1), SENSOR_Z)], -1)], 1)

    # ---- landmarks (spread tasks): discs of the cover radius, green while a robot covers them
    if scene.num_landmarks:
        covered = np.linalg.norm(xy[:, :, None] - landmark_xy[:, None], axis=-1).min(1) <= scene.cover_radius  # (S, L)
        L = scene.num_landmarks
        rec.send_columns("world/landmarks", indexes=times, columns=rr.Cylinders3D.columns(
            centers=np.concatenate([landmark_xy, np.full((S, L, 1), 0.002)], -1).reshape(-1, 3).astype(np.float32),
            radii=np.full(S * L, scene.cover_radius, dtype=np.float32), lengths=np.full(S * L, 0.004, dtype=np.float32),
            colors=rgba(LANDMARK_COLORS[covered.reshape(-1).astype(int)]),
            labels=np.tile(scene.node_names[R:], S).tolist()).partition(np.full(S, L)))

    # ---- sensing lines of the learners (the env does not report the opponents' sensing)
    seen = ep.seen & ep.alive[:, :, None] & (team == 0)[None, :, None]
    t, i, j = np.nonzero(seen)
    counts = np.bincount(t, minlength=S)
    rec.send_columns("world/sensing/lines/learners", indexes=times,
                     columns=bulk_columns(rr.LineStrips3D, strips=segments3d(eye[t, i], eye[t, j])).partition(counts))

    # ---- engagements: arrows on the step they happen, kill markers
    t, i = np.nonzero(ep.target >= 0)
    j = ep.target[t, i]
    a = np.concatenate([xy[t, i], np.full((len(t), 1), 0.13)], axis=1)
    b = np.concatenate([xy[t, j], np.full((len(t), 1), 0.13)], axis=1)
    v = b - a
    dist = np.linalg.norm(v, axis=1, keepdims=True)
    v = v * np.clip(1.0 - radii[j][:, None] / np.maximum(dist, 1e-9), 0.2, 1.0)  # tip at the target's rim
    heal = ep.heals[i]
    colors = np.where(heal[:, None], HEAL_COLOR, SHOT_COLORS[team[i]])
    for t_id, team_name in enumerate(("learners", "opponents")):
        sel = team[i] == t_id
        rec.send_columns(f"world/engagements/shots/{team_name}", indexes=times, columns=rr.Arrows3D.columns(
            origins=a[sel].astype(np.float32), vectors=v[sel].astype(np.float32),
            colors=rgba(colors[sel])).partition(np.bincount(t[sel], minlength=S)))
    killed = np.zeros((S, R), dtype=bool)
    killed[1:] = ep.alive[:-1] & ~ep.alive[1:]
    kt, kj = np.nonzero(killed)
    kpos = np.concatenate([xy[kt, kj], np.full((len(kt), 1), 0.2)], axis=1)
    rec.send_columns("world/engagements/kills", indexes=times, columns=rr.Points3D.columns(
        positions=kpos.astype(np.float32), labels=[f"{names[r]} destroyed" for r in kj]).partition(
        np.bincount(kt, minlength=S)))
    if len(kt):
        texts = []
        for tt, jj in zip(kt, kj):
            shooters = [names[s] for s in np.flatnonzero(ep.target[tt] == jj)]
            texts.append(f"step {steps[tt]}: {names[jj]} ({ep.units[jj]}) destroyed"
                         + (f" by {', '.join(shooters)}" if shooters else ""))
        rec.send_columns("events", indexes=_times(steps[kt], dt),
                         columns=rr.TextLog.columns(text=texts, level=["WARN"] * len(texts)))

    # ---- attention, per learner
    if ep.attention is not None:
        for learner in range(N):
            _log_attention(rec, scene, ep, learner, steps, eye, edge_min)

    # ---- plots
    for t_id, team_name in enumerate(("learners", "opponents")):
        rec.send_columns(f"plots/health/{team_name}", indexes=times,
                         columns=rr.Scalars.columns(scalars=team_health_fraction(ep, team, t_id)))
        rec.send_columns(f"plots/alive/{team_name}", indexes=times,
                         columns=rr.Scalars.columns(scalars=ep.alive[:, team == t_id].sum(1).astype(np.float64)))
    rec.send_columns("plots/return/return", indexes=times, columns=rr.Scalars.columns(scalars=ret))
    if S > 1:
        rec.send_columns("plots/return/reward", indexes=_times(steps[1:], dt),
                         columns=rr.Scalars.columns(scalars=ep.reward[1:]))
    if ep.value is not None:
        ok = np.isfinite(ep.value)
        rec.send_columns("plots/return/value", indexes=_times(steps[ok], dt),
                         columns=rr.Scalars.columns(scalars=ep.value[ok]))

    _at(rec, steps[-1], dt)
    outcome = "won" if ep.won else ("lost or drawn" if ep.done else "cut (recording stopped)")
    rec.log("events", rr.TextLog(f"episode {ep.index} ends at step {steps[-1]}: {outcome}, {ep.length} steps, "
                                 f"return {ep.episode_return:.2f}", level="INFO"))


def _log_attention(rec: rr.RecordingStream, scene: SceneInfo, ep: Episode, learner: int, steps: np.ndarray,
                   eye: np.ndarray, edge_min: float) -> None:
    assert ep.attention is not None
    dt = scene.control_dt
    A = ep.attention[:, learner]  # (S, M+1, M+1)
    valid = np.isfinite(A).all(axis=(1, 2))
    if not valid.any():
        return
    A = A[valid]
    st = steps[valid]
    times = _times(st, dt)
    node_robot = scene.node_robots(learner)
    sensed = sensed_nodes(ep, scene.entity_nodes, learner)[valid]  # (S', M+1)
    xy = node_positions(ep)[valid]
    S1 = len(st)

    # graph nodes: the sensed nodes at their arena positions; radius and label show the learner's weight
    t, k = np.nonzero(sensed)
    r = node_robot[k]
    w0 = A[t, 0, k]
    pos = np.stack([xy[t, r, 0], xy[t, r, 1]], axis=1) * GRAPH_SCALE
    pos[:, 1] *= -1  # the graph view's y axis points down; flip so it matches the arena seen from above
    colors = np.concatenate([TEAM_COLORS[scene.team], np.repeat(LANDMARK_COLORS[:1], scene.num_landmarks, 0)])[r]
    colors[k == 0] = [255, 193, 7, 255]  # the learner itself in amber
    node_radii = np.where(k == 0, 14.0, 6.0 + 30.0 * w0)
    q = np.rint(np.clip(w0, 0.0, 1.0) * 100).astype(np.int64)
    labels = take_strings(_weight_labels(scene), np.where(k == 0, len(scene.node_names) * 101, 0) + r * 101 + q)
    rec.send_columns(f"attention/L{learner}/graph", indexes=times, columns=rr.GraphNodes.columns(
        node_ids=take_strings(_names(scene), r), positions=pos.astype(np.float32), colors=rgba(colors), labels=labels,
        radii=node_radii.astype(np.float32)).partition(np.bincount(t, minlength=S1)))

    # graph edges k -> j between sensed nodes where k attends to j more than uniformly (1/n) and >= edge_min
    M1 = A.shape[1]
    n = sensed.sum(1, keepdims=True)[..., None].astype(np.float64)  # (S', 1, 1) sensed nodes
    keep = (sensed[:, :, None] & sensed[:, None, :] & ~np.eye(M1, dtype=bool)[None]
            & (A >= np.maximum(edge_min, 1.0 / np.maximum(n, 1.0))))
    t, k, j = np.nonzero(keep)
    rec.send_columns(f"attention/L{learner}/graph", indexes=times, columns=rr.GraphEdges.columns(
        edges=utf8_pairs(_names(scene), node_robot[k], node_robot[j])).partition(np.bincount(t, minlength=S1)))

    # the full matrix as a heat map
    rec.send_columns(f"attention/L{learner}/matrix", indexes=times,
                     columns=bulk_columns(rr.Tensor, data=tensors(A, ["from node", "to node"]),
                                     value_range=np.tile([0.0, 1.0], (S1, 1))))

    # 3D: learner -> each sensed entity, width and colour encode its weight
    t, k = np.nonzero(sensed[:, 1:])
    k = k + 1
    w = A[t, 0, k]
    e = eye[valid]
    a = e[t, learner] + [0, 0, 0.12]
    b = e[t, node_robot[k]] + [0, 0, 0.12]
    rec.send_columns(f"world/attention/L{learner}", indexes=times, columns=bulk_columns(
        rr.LineStrips3D, strips=segments3d(a, b), radii=(0.003 + 0.03 * w).astype(np.float32),
        colors=rgba(colormap(w, alpha=230))).partition(np.bincount(t, minlength=S1)))


_LABELS: dict[tuple[str, ...], tuple[np.ndarray, np.ndarray]] = {}


def _names(scene: SceneInfo) -> np.ndarray:
    return _tables(scene)[0]


def _weight_labels(scene: SceneInfo) -> np.ndarray:
    """``"{name} {w:.2f}"`` for every node and w in 0.00..1.00, then the same with ``(self)``: indexed in C."""
    return _tables(scene)[1]


def _tables(scene: SceneInfo) -> tuple[np.ndarray, np.ndarray]:
    key = tuple(scene.node_names)
    if key not in _LABELS:
        labels = [f"{n} {q / 100:.2f}" for n in key for q in range(101)]
        labels += [f"{n} (self) {q / 100:.2f}" for n in key for q in range(101)]
        _LABELS[key] = (np.array(key, dtype=object), np.array(labels, dtype=object))
    return _LABELS[key]


def _info_markdown(scene: SceneInfo, episodes: Sequence[Episode], description: str) -> str:
    rows = [f"| {e.index} | {e.length} | {'won' if e.won else ('lost/draw' if e.done else 'cut')} | "
            f"{e.episode_return:.2f} |" for e in episodes]
    return "\n".join([
        f"# hgap-mj recording: {scene.task}", "", description, "",
        "| episode | steps | outcome | return |", "|---|---|---|---|", *rows, "",
        "Toggle `world/sensing` (FOV wedges, sight circles, sensing lines), `world/trails` and `world/attention` "
        "in the blueprint panel. Shots are arrows on the step they happen (cyan learners, orange opponents, "
        "green heals); yellow markers are kills; wrecks are grey.",
    ])
