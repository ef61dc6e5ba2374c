"""``swarm explain``: one agent's decision at one moment of a run, in words and drawn.

:func:`find_decision` reads the ``/decisions`` message of the tick (swarm.diagnostics) and
the ``/actions`` the world applied; :func:`recompute` decides again from the logged inputs
(:func:`rlorca.decision.decide`, with the run's setup.json), which for a ``full`` log gives
the logged action to the bit; :func:`explain_text` says what the agent faced and chose;
:func:`draw_decision` draws the action plane (the action box, each neighbour's ORCA
half-plane, the preferred, the chosen and the applied action) beside the scene around it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Moment:
    """Agent ``agent``'s decision applied during tick ``tick`` (logged at ``time`` [s])."""

    agent: int
    tick: int
    time: float
    level: str
    violation: float | None
    used: int | None
    binding: int | None
    view_tick: int | None
    lead: int | None
    detail: dict[str, Any] | None  #: full only
    applied: np.ndarray  #: (2,) [rad, m/s^2] what the world applied (/actions)
    applied_combined: np.ndarray  #: (2,) before the safety layer, as /actions has it
    status: int  #: /actions status code
    backing: bool
    actual_state: np.ndarray  #: (4,) the agent's state when the action was applied (start of the tick)


def find_decision(run_dir: Path, agent: int, at: float, dt: float) -> Moment:
    """The decision of agent ``agent`` applied from time ``at`` [s] (the nearest tick) for
    one tick. ValueError says what is missing."""
    from mcap.reader import make_reader

    from swarm.diagnostics import TOPIC_DECISIONS
    from swarm.runlog import LOG_FILE, read_run_log

    log = read_run_log(run_dir)
    if not len(log.ticks):
        raise ValueError("the log holds no tick")
    view = int(round(at / dt))
    tick = min(max(view + 1, int(log.ticks[0])), int(log.ticks[-1]))
    message = None
    with open(Path(run_dir) / LOG_FILE, "rb") as f:
        try:
            messages = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=[TOPIC_DECISIONS])]
        except Exception:  # noqa: BLE001 - a truncated file: read it record by record
            messages = _streamed_decisions(Path(run_dir) / LOG_FILE)
    for candidate in messages:
        if candidate["tick"] == tick:
            message = candidate
            break
    if message is None:
        why = ("it was run with --diagnostics off" if not messages else
               f"it has decisions for ticks {messages[0]['tick']} to {messages[-1]['tick']} only")
        raise ValueError(f"the log holds no decisions of tick {tick}: {why}")
    row = int(np.flatnonzero(log.ticks == tick)[0])
    detail = message.get("detail", [None] * log.agents)[agent] if message["level"] == "full" else None
    return Moment(agent, tick, float(message["time"]), message["level"], message["violation"][agent],
                  message["used"][agent], message["binding"][agent], message["view_tick"][agent],
                  message.get("lead", [None] * log.agents)[agent], detail,
                  log.actions[row, agent].copy(), log.combined[row, agent].copy(), int(log.status[row, agent]),
                  bool(log.backing[row, agent]) if log.backing is not None else False,
                  (log.states[row - 1, agent] if row > 0 else log.starts[agent]).copy())


def _streamed_decisions(path: Path) -> list[dict[str, Any]]:
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    from swarm.diagnostics import TOPIC_DECISIONS

    out, channel = [], None
    with open(path, "rb") as f:
        records = StreamReader(f).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception:  # noqa: BLE001 - the file ends mid-record
                break
            if isinstance(record, Channel) and record.topic == TOPIC_DECISIONS:
                channel = record.id
            elif isinstance(record, Message) and record.channel_id == channel:
                out.append(json.loads(record.data))
    return out


@dataclass(frozen=True)
class Setting:
    """What a run decided with: its method, robot, parameters, policy and dt."""

    method: str
    bike: Any
    params: Any
    policy: Any
    dt: float
    obstacles: Any = None  #: rlorca.obstacles.ObstacleMap, or None for none
    fleet: Any = None  #: rlorca.dynamics.fleet.Fleet: each agent's robot model (None: all ``bike``)

    def robot(self, agent: int) -> Any:
        return self.bike if self.fleet is None else self.fleet.models[agent]


def setting_of(run_dir: Path) -> Setting:
    from swarm.options import load_policy
    from swarm.runsetup import read_setup

    from rlorca.obstacles import ObstacleMap, Polygon

    setup = read_setup(run_dir)
    policy = load_policy(setup.method, setup.policy, setup.model_policies).decider
    obstacles = ObstacleMap(tuple(Polygon(v) for v in setup.scenario.obstacles)) if setup.scenario.obstacles else None
    return Setting(setup.method, setup.scenario.robot, setup.decision, policy, setup.timing.period, obstacles,
                   setup.scenario.fleet())


def recompute(detail: dict[str, Any], setting: Setting, agent: int) -> Any:
    """Agent ``agent``'s decision again, from a full record's inputs:
    :class:`rlorca.decision.Decision`."""
    from rlorca.decision import decide

    params = replace(setting.params, safety_margin=float(detail["safety_margin"]))
    return decide(np.array(detail["state"]), np.array(detail["velocity"]), np.array(detail["goal"]),
                  np.array(detail["nbr_positions"]).reshape(-1, 2), np.array(detail["nbr_velocities"]).reshape(-1, 2),
                  bool(detail["arrived"]), bool(detail["backing"]), policy=setting.policy, method=setting.method,
                  bike=setting.robot(agent), params=params, dt=setting.dt, obstacles=setting.obstacles,
                  nudge=float(detail.get("nudge", 0.0)),
                  nbr_radii=_decision_radii(detail))


def _decision_radii(detail: dict[str, Any]) -> np.ndarray | None:
    """[m] the neighbours' discs as the decision took them: their radii, grown by the stale-data
    margins (rlorca.decision.stale_margins) when the record has them; None if it has no radii."""
    if not detail.get("nbr_radii"):
        return None
    radii = np.array(detail["nbr_radii"])
    return radii + np.array(detail["nbr_margins"]) if detail.get("nbr_margins") else radii


def action_box(detail: dict[str, Any], setting: Setting, agent: int) -> tuple[np.ndarray, np.ndarray]:
    """[rad, m/s^2] the physical action box ``(lo, hi)`` the decision chose in."""
    from rlorca.decision import action_box as normalised_box

    params = replace(setting.params, safety_margin=float(detail["safety_margin"]))
    lo, hi = normalised_box(np.array([detail["state"]]), np.array([detail["goal"]]), np.array([detail["arrived"]]),
                            np.array([detail["backing"]]), setting.robot(agent), params, setting.dt)
    scale = setting.robot(agent).action_scale
    return lo[0] * scale, hi[0] * scale


def constraint_table(detail: dict[str, Any], setting: Setting, agent: int) -> list[dict[str, Any]]:
    """Per neighbour used: its id, distance [m], closing speed [m/s] and the slack [m/s] of
    its half-plane at the chosen action (negative: violated; about 0: binding)."""
    state = np.array(detail["state"])
    robot = setting.robot(agent)
    scale = robot.action_scale
    u = np.array(detail["action"]) / scale
    radii = detail.get("nbr_radii") or [robot.radius] * len(detail["neighbours"])
    rows, rhs = np.array(detail["rows"]).reshape(-1, 2), np.array(detail["rhs"])
    m = int(detail.get("obstacle_lines", 0))
    out = [{"id": f"edge {e}", "distance": None, "clearance": None, "closing": None,
            "slack": float(rows[e] @ u - rhs[e])} for e in range(m)]
    rows, rhs = rows[m:], rhs[m:]
    for j, ident in enumerate(detail["neighbours"]):
        offset = np.array(detail["nbr_positions"][j]) - state[:2]
        distance = float(np.hypot(*offset))
        relative = np.array(detail["velocity"]) - np.array(detail["nbr_velocities"][j])
        closing = float(relative @ offset / max(distance, 1e-12))
        slack = float(rows[j] @ u - rhs[j]) if j < len(rows) else None
        out.append({"id": ident, "distance": distance, "clearance": distance - robot.radius - radii[j],
                    "closing": closing, "slack": slack})
    return out


def explain_text(moment: Moment, setting: Setting | None) -> str:
    """What agent ``moment.agent`` faced and chose, as lines of text."""
    from swarm.diagnostics import BINDING_TOL
    from swarm.runlog import STATUS_NAMES

    status = STATUS_NAMES[moment.status] if 0 <= moment.status < len(STATUS_NAMES) else str(moment.status)
    dt = setting.dt if setting else 0.05
    view = ("" if moment.view_tick is None else
            f"; decided on the view of tick {moment.view_tick}, {moment.view_tick * dt:.2f} s")
    lines = [f"agent {moment.agent}, tick {moment.tick} "
             f"(applied from {moment.time - dt:.2f} to {moment.time:.2f} s{view})"]
    lines.append(f"  applied   steer {moment.applied[0]:+.4f} rad, accel {moment.applied[1]:+.4f} m/s^2 "
                 f"(safety status {status}{', backing off' if moment.backing else ''})")
    lines.append(f"  preferred steer {moment.applied_combined[0]:+.4f} rad, accel {moment.applied_combined[1]:+.4f} "
                 "m/s^2 (the policy's combined action, before the safety layer)")
    if moment.violation is None:
        lines.append("  its decision record did not reach the log (lost, or the world braked the vehicle)")
        return "\n".join(lines)
    lines.append(f"  QP slack (violation) {moment.violation:.4f} m/s; neighbours used {moment.used}, "
                 f"binding constraints {moment.binding}")
    if moment.detail is None or setting is None:
        lines.append("  (diagnostics summary: rerun with --diagnostics full for the constraints and the drawing)")
        return "\n".join(lines)
    d = moment.detail
    decided = np.array(d["action"])
    if not np.array_equal(decided, moment.applied):
        lines.append(f"  the agent decided steer {decided[0]:+.6f}, accel {decided[1]:+.6f} on this view; the world "
                     "applied another action (this decision's action came too late or was lost: it held an "
                     "earlier one, or braked)")
    elif moment.view_tick is not None and moment.lead is not None and moment.view_tick != moment.tick - 1:
        if moment.lead:
            lines.append(f"  decided {moment.lead} ticks ahead of its view (latency: its own state and its "
                         "neighbours' rolled forward to the tick the action was meant for)")
        held = moment.tick - 1 - (moment.view_tick + moment.lead)
        if held > 0:
            lines.append(f"  applied {held} tick{'s' if held > 1 else ''} later than meant: the world held it, "
                         "no newer action had come")
    state = d["state"]
    lines.append(f"  state x {state[0]:+.3f} m, y {state[1]:+.3f} m, heading {state[2]:+.3f} rad, "
                 f"speed {state[3]:+.3f} m/s; aiming at ({d['goal'][0]:+.3f}, {d['goal'][1]:+.3f}){'; arrived' if d['arrived'] else ''}"
                 f"; safety margin {d['safety_margin']:.3f} m"
                 + (f", neighbours' discs grown by up to {max(d['nbr_margins']):.3f} m for the age of the data"
                    if d.get("nbr_margins") else ""))
    actual = moment.actual_state
    off = float(np.hypot(actual[0] - state[0], actual[1] - state[1]))
    if off > 1e-9 or abs(actual[3] - state[3]) > 1e-9:
        lines.append(f"  when the action was applied it was at x {actual[0]:+.3f} m, y {actual[1]:+.3f} m, speed "
                     f"{actual[3]:+.3f} m/s: {off:.3f} m and {actual[3] - state[3]:+.3f} m/s off what it decided on")
    lines.append("  neighbour  distance  clearance  closing    slack")
    for row in constraint_table(d, setting, moment.agent):
        slack = "      -" if row["slack"] is None else f"{row['slack']:+8.4f}"
        flag = "  binding" if row["slack"] is not None and abs(row["slack"]) <= BINDING_TOL else (
            "  violated" if row["slack"] is not None and row["slack"] < -BINDING_TOL else "")
        if row["distance"] is None:  # a static obstacle's edge
            lines.append(f"  {row['id']:>9}  {'':>8}  {'':>9}  {'':>8} {slack}{flag}")
            continue
        lines.append(f"  {row['id']:9d}  {row['distance']:6.3f} m  {row['clearance']:+7.3f} m  "
                     f"{row['closing']:+5.2f} m/s {slack}{flag}")
    again = recompute(d, setting, moment.agent)
    same = np.array_equal(again.action, decided)
    lines.append("  recomputed from these inputs: " + ("the same action, to the bit" if same else
                 f"steer {again.action[0]:+.6f}, accel {again.action[1]:+.6f} (differs: another build or setup)"))
    return "\n".join(lines)


def draw_decision(moment: Moment, setting: Setting, out: Path) -> None:
    """The decision as a PNG at ``out``: the action plane and the scene around the agent."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    d = moment.detail
    assert d is not None
    robot = setting.robot(moment.agent)
    scale = robot.action_scale
    lo, hi = action_box(d, setting, moment.agent)
    rows, rhs = np.array(d["rows"]).reshape(-1, 2), np.array(d["rhs"])
    fig, (plane, scene) = plt.subplots(1, 2, figsize=(12, 5.6))
    pad = 0.15 * (scale[0] + scale[1]) / 2
    x0, x1 = -scale[0] - pad * scale[0] / scale[1], scale[0] + pad * scale[0] / scale[1]
    y0, y1 = -scale[1] - pad, scale[1] + pad
    plane.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], fill=False, lw=2, ec="k",
                              label="action box"))
    gx, gy = np.meshgrid(np.linspace(x0, x1, 300), np.linspace(y0, y1, 300))
    palette = [c for i, c in enumerate(plt.cm.tab10.colors) if i != 2]  # green is the agent's own
    m_lines = int(d.get("obstacle_lines", 0))
    colours = [palette[j % len(palette)] for j in range(max(len(rows), len(d["neighbours"]) + m_lines, 1))]
    clear = 0
    for j in range(len(rows)):
        # rows u >= rhs, u = a / scale: the physical half-plane (rows / scale) . a >= rhs
        n = rows[j] / scale
        inside = n[0] * gx + n[1] * gy - rhs[j] >= 0
        if inside.all():
            clear += 1  # safe everywhere in view: nothing to draw
            continue
        plane.contourf(gx, gy, (~inside).astype(float), levels=[0.5, 1.5], colors=[colours[j]], alpha=0.15)
        if not (~inside).all():
            plane.contour(gx, gy, n[0] * gx + n[1] * gy - rhs[j], levels=[0.0], colors=[colours[j]], linewidths=1.5)
        whole = " (unsafe everywhere)" if (~inside).all() else ""
        m = int(d.get("obstacle_lines", 0))
        who = f"obstacle edge {j}" if j < m else f"agent {d['neighbours'][j - m]}"
        plane.plot([], [], color=colours[j], lw=6, alpha=0.4, label=f"unsafe for {who}{whole}")
    if clear:
        plane.plot([], [], " ", label=f"{clear} more half-plane{'s' if clear > 1 else ''}: safe everywhere here")
    combined, decided = np.array(d["combined"]), np.array(d["action"])
    plane.plot(*combined, "*", ms=16, color="tab:blue", label="preferred (policy, combined)")
    plane.plot(*decided, "o", ms=10, color="tab:green", label="chosen by the QP")
    if not np.array_equal(decided, moment.applied):
        plane.plot(*moment.applied, "X", ms=11, color="tab:red", label="applied by the world")
    plane.set(xlim=(x0, x1), ylim=(y0, y1), xlabel="steering [rad]", ylabel="acceleration [m/s^2]",
              title=f"agent {moment.agent}, tick {moment.tick}: action space\nslack {moment.violation:.3f} m/s, "
                    f"{moment.binding} of {moment.used} constraints binding")
    plane.legend(loc="upper left", fontsize=7, framealpha=0.85)
    plane.grid(alpha=0.3)

    state = np.array(d["state"])
    radius = robot.radius
    nbr_radii = d.get("nbr_radii") or [radius] * len(d["neighbours"])
    scene.add_patch(Circle(state[:2], radius, color="tab:green", alpha=0.6))
    actual = moment.actual_state
    if float(np.hypot(*(actual[:2] - state[:2]))) > 1e-9 or abs(actual[3] - state[3]) > 1e-9:
        scene.add_patch(Circle(actual[:2], radius, fill=False, ls="--", lw=1.5, ec="tab:red"))
        scene.annotate(f"where it was: {actual[3]:+.2f} m/s\n(it decided on {state[3]:+.2f} m/s)",
                       actual[:2] + np.array([radius, -radius]), color="tab:red", fontsize=8)
    scene.arrow(*state[:2], *(np.array(d["velocity"]) * 0.5), width=0.02, color="tab:green", length_includes_head=True)
    heading = np.array([np.cos(state[2]), np.sin(state[2])]) * 1.5 * radius
    scene.plot(*np.stack([state[:2], state[:2] + heading]).T, "k-", lw=2)
    scene.annotate(str(moment.agent), state[:2], ha="center", va="center", fontsize=9, weight="bold")
    for j, ident in enumerate(d["neighbours"]):
        p, v = np.array(d["nbr_positions"][j]), np.array(d["nbr_velocities"][j])
        colour = colours[j + m_lines]
        scene.add_patch(Circle(p, nbr_radii[j], color=colour, alpha=0.45))
        scene.arrow(*p, *(v * 0.5), width=0.02, color=colour, length_includes_head=True)
        scene.annotate(str(ident), p, ha="center", va="center", fontsize=9)
    scene.plot(*d["goal"], "x", ms=10, color="tab:green")
    middle, half = state[:2], 1.6  # [m] round the agent: the neighbours that matter
    to_goal = np.array(d["goal"]) - state[:2]
    if np.max(np.abs(to_goal)) > half:  # the goal out of view: an arrow towards it
        tip = state[:2] + to_goal / np.max(np.abs(to_goal)) * (half - 0.15)
        scene.annotate("goal", tip, xytext=state[:2] + (tip - state[:2]) * 0.6, color="tab:green", fontsize=8,
                       arrowprops=dict(arrowstyle="->", color="tab:green"))
    scene.set(xlim=(middle[0] - half, middle[0] + half), ylim=(middle[1] - half, middle[1] + half), aspect="equal",
              xlabel="x [m]", ylabel="y [m]",
              title="the scene it decided on (arrows: velocity over 0.5 s)")
    scene.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
