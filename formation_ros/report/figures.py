"""PNG figures like Paper 1's, drawn on matplotlib's Agg canvas (no display needed).

trajectories.png: paths with robot outlines at regular times (Fig. 5/6, 9/10), and the recorded
  obstacles (/formation/obstacles) faint: a static one where it stands, a moving one where it was
  at each outline time, its path dotted and its final position outlined (Fig. 15/16);
separation_errors.png and bearing_errors.png: all followers vs time (Fig. 7/8, 13/14);
desired_<follower>.png: L_ijd(t) and ψ_ijd(t) of one follower (Fig. 11/12), with the slot dashed
  and the intervals where the set-point is off the slot (the avoidance bend and return, a
  reshaping) shaded;
comparison_trajectories.png and comparison_separation_errors.png: several bags overlaid (Fig. 6).
"""

import math
from pathlib import Path
from typing import Sequence

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle as Disc, Patch, Polygon
import numpy as np

from formation_ros.core.geometry import RobotState, wrap_angle
from formation_ros.core.obstacles import Circle, Segment, Shape
from formation_ros.core.timing import NS_PER_S
from formation_ros.report.analysis import (Analysis, BENT_BEARING, BENT_SEPARATION,
                                           FollowerSeries, SETTLE_BEARING, SETTLE_SEPARATION)
from formation_ros.report.bag import ObstacleSeries, RobotData

DPI = 150
BAG_STYLES = ('-', '--', ':', '-.')  # one line style per bag in comparisons
SNAPSHOTS = 8  # about this many outlines along a trajectory
# Robot outline in the body frame [m]: a triangle from behind the rear axle (base_link) to the
# front point d ahead, as wide as the wheel track.
_REAR, _HALF_WIDTH = 0.12, 0.2
_OBSTACLE_COLOR, _OBSTACLE_EDGE = '0.55', '0.3'
_OBSTACLE_ALPHA = 0.35  # a static obstacle, and a moving one's final position
_OBSTACLE_TRACE_ALPHA = 0.18  # a moving obstacle at the outline times
_MOVED = 1e-9  # [m] an obstacle whose anchor moves further than this is drawn as moving


def _colors(analyses: Sequence[Analysis]) -> dict[str, str]:
    """One colour per robot name, in team order over all bags."""
    names = dict.fromkeys(member.name for a in analyses for member in a.team.members)
    return {name: f'C{index % 10}' for index, name in enumerate(names)}


def _role(analysis: Analysis, name: str) -> str:
    leader = analysis.team.member(name).leader
    return f'{name} (follows {leader})' if leader else f'{name} (leader)'


def _snapshot_period(duration: float) -> float:
    """A round period [s] giving about SNAPSHOTS outlines over the run."""
    raw = max(duration, 1e-6) / SNAPSHOTS  # a bag of one instant: outlines >= 1 ns apart
    scale = 10.0 ** math.floor(math.log10(raw))
    return scale * next(step for step in (1.0, 2.0, 2.5, 5.0, 10.0) if step * scale >= raw)


def _labels(analyses: Sequence[Analysis]) -> list[str]:
    """The bags' scenario names, or their paths where names repeat."""
    labels = [analysis.label for analysis in analyses]
    if len(set(labels)) < len(labels):
        return [str(analysis.bag.path) for analysis in analyses]
    return labels


def _state_at(robot: RobotData, stamp: int) -> RobotState | None:
    index = int(robot.odom.at(np.array([stamp]))[0])
    return None if index < 0 else robot.pose(index)


def _outline(state: RobotState, front_offset: float) -> np.ndarray:
    c, s = math.cos(state.yaw), math.sin(state.yaw)
    body = ((front_offset, 0.0), (-_REAR, _HALF_WIDTH), (-_REAR, -_HALF_WIDTH))
    return np.array([(state.x + c * bx - s * by, state.y + s * bx + c * by) for bx, by in body])


def _draw_snapshots(ax: Axes, analysis: Analysis, colors: dict[str, str], style: str,
                    period: float, labelled: bool) -> None:
    """Outlines every `period` [s], each follower's L_ij drawn from its leader's rear axle."""
    bag = analysis.bag
    for stamp in range(bag.start, bag.end + 1, round(period * NS_PER_S)):
        states = {m.name: _state_at(bag.robots[m.name], stamp) for m in analysis.team.members
                  if m.name in bag.robots}
        for member in analysis.team.members:
            state = states.get(member.name)
            if state is None:
                continue
            ax.add_patch(Polygon(_outline(state, member.front_offset), closed=True,
                                 facecolor=colors[member.name], edgecolor='black',
                                 linewidth=0.6, linestyle=style, alpha=0.85, zorder=3))
            leader = states.get(member.leader) if member.leader else None
            if leader is not None:
                front = state.front_point(member.front_offset)
                ax.plot([leader.x, front[0]], [leader.y, front[1]], color='0.55',
                        linewidth=0.6, linestyle=style, zorder=1)
        head = states.get(analysis.team.members[0].name)
        if labelled and head is not None:
            ax.annotate(f't = {(stamp - bag.start) / NS_PER_S:g} s', (head.x, head.y),
                        xytext=(8, -12), textcoords='offset points', fontsize=7, color='0.3',
                        bbox={'boxstyle': 'round,pad=0.15', 'facecolor': 'white',
                              'edgecolor': 'none', 'alpha': 0.7}, zorder=4)


def _anchor(shape: Shape) -> tuple[float, float]:
    """A point that moves with the shape: a circle's centre, else the mean of its corners."""
    if isinstance(shape, Circle):
        return shape.center
    corners = (shape.a, shape.b) if isinstance(shape, Segment) else shape.vertices
    return tuple(np.mean(np.array(corners), axis=0).tolist())


def _shape_patch(shape: Shape, alpha: float, style: str, edge: bool) -> Patch:
    """A matplotlib patch of an obstacle (a segment as a thick open line)."""
    common = {'linestyle': style, 'zorder': 0.5}
    if isinstance(shape, Segment):
        return Polygon(np.array((shape.a, shape.b)), closed=False, fill=False, linewidth=2.5,
                       edgecolor=_OBSTACLE_EDGE, alpha=max(alpha, 0.3), **common)
    edges = {'edgecolor': _OBSTACLE_EDGE if edge else (*_rgb(_OBSTACLE_EDGE), 0.3),
             'linewidth': 0.8 if edge else 0.5}
    if isinstance(shape, Circle):
        return Disc(shape.center, shape.radius, facecolor=(*_rgb(_OBSTACLE_COLOR), alpha),
                    **edges, **common)
    return Polygon(np.array(shape.vertices), closed=True,
                   facecolor=(*_rgb(_OBSTACLE_COLOR), alpha), **edges, **common)


def _rgb(grey: str) -> tuple[float, float, float]:
    return (float(grey),) * 3


def _tracks(series: ObstacleSeries) -> list[list[tuple[int, Shape]]]:
    """Per obstacle (marker index), its (row, shape) in every message that has it."""
    count = max(map(len, series.shapes), default=0)
    return [[(row, shapes[k]) for row, shapes in enumerate(series.shapes) if k < len(shapes)]
            for k in range(count)]


def _draw_obstacles(ax: Axes, analysis: Analysis, style: str, period: float,
                    drawn: set[Shape]) -> bool:
    """The bag's obstacles (static ones in `drawn` are skipped); True when one moved."""
    series, bag = analysis.bag.obstacles, analysis.bag
    if series is None:
        return False
    stamps = np.arange(bag.start, bag.end + 1, round(period * NS_PER_S), dtype=np.int64)
    snapshots = {int(row) for row in series.at(stamps) if row >= 0}
    any_moving = False
    for track in _tracks(series):
        anchors = np.array([_anchor(shape) for _, shape in track])
        if np.ptp(anchors, axis=0).max() <= _MOVED:
            if track[-1][1] not in drawn:
                drawn.add(track[-1][1])
                ax.add_patch(_shape_patch(track[-1][1], _OBSTACLE_ALPHA, style, edge=True))
            continue
        any_moving = True
        shown = {track[-1][1]}  # one faint patch per distinct position (it waits until seen)
        for row, shape in track:
            if row in snapshots and shape not in shown:
                shown.add(shape)
                ax.add_patch(_shape_patch(shape, _OBSTACLE_TRACE_ALPHA, style, edge=False))
        ax.plot(anchors[:, 0], anchors[:, 1], color=_OBSTACLE_EDGE, linestyle=':',
                linewidth=1.0, zorder=0.6)
        ax.add_patch(_shape_patch(track[-1][1], _OBSTACLE_ALPHA, style, edge=True))
    return any_moving


def _obstacle_legend(figure: Figure, moving: bool) -> None:
    """A legend of the obstacle drawing (its artists carry no labels: the robot legend)."""
    colour = (*_rgb(_OBSTACLE_COLOR), _OBSTACLE_ALPHA)
    handles = [Patch(facecolor=colour, edgecolor=_OBSTACLE_EDGE,
                     label='obstacle' + (' (a moving one: final position)' if moving else ''))]
    if moving:
        handles += [Patch(facecolor=(*_rgb(_OBSTACLE_COLOR), _OBSTACLE_TRACE_ALPHA),
                          edgecolor=(*_rgb(_OBSTACLE_EDGE), 0.3),
                          label='moving obstacle at outline times'),
                    Line2D([], [], color=_OBSTACLE_EDGE, linestyle=':',
                           label='moving obstacle path')]
    figure.legend(handles=handles, loc='outside right center', fontsize=8, title='obstacles')


def _draw_paths(ax: Axes, analysis: Analysis, colors: dict[str, str], style: str,
                labelled: bool) -> None:
    """base_link paths, and each leader's reference cart (its formation/target) thin dashed."""
    for member in analysis.team.members:
        robot = analysis.bag.robots.get(member.name)
        if robot is None:
            continue
        xy = robot.odom.values
        ax.plot(xy[:, 0], xy[:, 1], color=colors[member.name], linestyle=style, linewidth=1.4,
                label=_role(analysis, member.name) if labelled else None, zorder=2)
        if member.leader is None and robot.target is not None:
            cart = robot.target.values
            ax.plot(cart[:, 0], cart[:, 1], color='black', linestyle=(0, (4, 3)),
                    linewidth=0.7, label=f'{member.name} reference' if labelled else None,
                    zorder=2)


def _new_figure(width: float, height: float, rows: int = 1) -> tuple[Figure, list[Axes]]:
    figure = Figure(figsize=(width, height), layout='constrained')
    FigureCanvasAgg(figure)
    return figure, list(figure.subplots(rows, 1, squeeze=False)[:, 0])


def _save(figure: Figure, path: Path) -> Path:
    figure.savefig(path, dpi=DPI)
    return path


def _bag_legend(figure: Figure, analyses: Sequence[Analysis]) -> None:
    """A second legend: the line style of each bag."""
    handles = [Line2D([], [], color='black', linestyle=BAG_STYLES[i % len(BAG_STYLES)],
                      label=label) for i, label in enumerate(_labels(analyses))]
    figure.legend(handles=handles, loc='outside right lower', fontsize=8, title='bag')


def trajectory_figure(analyses: Sequence[Analysis], path: Path) -> Path:
    """Trajectories of one bag, or of several overlaid (a line style per bag)."""
    figure, (ax,) = _new_figure(8.0, 7.0)
    colors = _colors(analyses)
    period = _snapshot_period(analyses[0].bag.duration)
    drawn: set[Shape] = set()  # static obstacles already drawn (by an earlier bag)
    moving = False
    for index, analysis in enumerate(analyses):
        style = BAG_STYLES[index % len(BAG_STYLES)]
        moving |= _draw_obstacles(ax, analysis, style, period, drawn)
        _draw_paths(ax, analysis, colors, style, labelled=index == 0)
        _draw_snapshots(ax, analysis, colors, style, period, labelled=index == 0)
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.grid(True, linewidth=0.4, alpha=0.5)
    ax.set_title(f'Formation trajectories: {" vs ".join(_labels(analyses))}\n'
                 f'(outlines every {period:g} s; grey: leader rear axle to follower front point)',
                 fontsize=10)
    if len(analyses) > 1:
        _bag_legend(figure, analyses)
    if any(analysis.bag.obstacles is not None for analysis in analyses):
        _obstacle_legend(figure, moving)
    figure.legend(loc='outside right upper', fontsize=8, title='robot')
    return _save(figure, path)


def _error_values(series: FollowerSeries, quantity: str) -> np.ndarray:
    if quantity == 'separation':
        return series.separation_error
    return np.degrees(series.bearing_error)


# quantity -> (axis label, settle band, its unit)
_ERROR_LABELS = {'separation': ('separation error $L_{ij} - L_{ijd}$ [m]',
                                SETTLE_SEPARATION, ' m'),
                 'bearing': ('bearing error $\\psi_{ij} - \\psi_{ijd}$ [deg]',
                             math.degrees(SETTLE_BEARING), '°')}


def error_figure(analyses: Sequence[Analysis], quantity: str, path: Path) -> Path:
    """Separation or bearing errors of all followers: whole run, and after the transient."""
    label, band, unit = _ERROR_LABELS[quantity]
    figure, (whole, late) = _new_figure(9.0, 7.0, rows=2)
    colors = _colors(analyses)
    transient = analyses[0].team.transient
    for index, analysis in enumerate(analyses):
        style = BAG_STYLES[index % len(BAG_STYLES)]
        for name, series in analysis.followers.items():
            values = _error_values(series, quantity)
            after = series.t >= analysis.team.transient
            whole.plot(series.t, values, color=colors[name], linestyle=style, linewidth=1.0,
                       label=name if index == 0 else None)
            late.plot(series.t[after], values[after], color=colors[name], linestyle=style,
                      linewidth=1.0)
    for sign in (1.0, -1.0):
        whole.axhline(sign * band, color='0.4', linestyle=':', linewidth=0.8)
    whole.axvline(transient, color='0.4', linestyle='--', linewidth=0.8)
    whole.set_title(f'{quantity.capitalize()} errors of the followers '
                    f'(dotted: ±{band:g}{unit}, dashed: end of the transient)', fontsize=10)
    late.set_title(f'after the transient (t ≥ {transient:.3g} s)', fontsize=10)
    for ax in (whole, late):
        ax.axhline(0.0, color='black', linewidth=0.5)
        ax.set_xlabel('t [s]')
        ax.set_ylabel(label)
        ax.grid(True, linewidth=0.4, alpha=0.5)
    if len(analyses) > 1:
        _bag_legend(figure, analyses)
    figure.legend(loc='outside right upper', fontsize=8, title='follower')
    return _save(figure, path)


def _at_least(ax: Axes, values: np.ndarray, span: float) -> None:
    """Set y limits at least `span` apart, so that a constant reads as one."""
    if not values.size:
        return
    low, high = float(np.min(values)), float(np.max(values))
    if high - low < span:
        middle = 0.5 * (low + high)
        ax.set_ylim(middle - 0.5 * span, middle + 0.5 * span)
    ax.ticklabel_format(axis='y', useOffset=False)


def _shade_bends(axes: Sequence[Axes], series: FollowerSeries) -> bool:
    """Shade where the set-point is off the slot, half a sample wider each side; True if any."""
    spans = series.bent_intervals()
    half = 0.5 * float(np.median(np.diff(series.t))) if series.t.size > 1 else 0.0
    for ax in axes:
        for start, stop in spans:
            ax.axvspan(start - half, stop + half, color='tab:orange', alpha=0.15, linewidth=0,
                       zorder=0)
    return bool(spans)


def desired_figure(analysis: Analysis, follower: str, path: Path) -> Path:
    """L_ijd(t) and ψ_ijd(t) of one follower (Fig. 11/12), the slot and the bends shaded."""
    series = analysis.followers[follower]
    figure, (top, bottom) = _new_figure(9.0, 6.0, rows=2)
    color = _colors([analysis])[follower]
    bearing = np.degrees(np.unwrap(series.desired_bearing))  # a column's ±180° in one piece
    top.plot(series.t, series.desired_separation, color=color, label='$L_{ijd}(t)$')
    bottom.plot(series.t, bearing, color=color, label='$\\psi_{ijd}(t)$')
    separation_slot, bearing_slot = series.slot
    if series.t.size:  # the slot's bearing on the branch of the plotted values
        bearing_slot = math.radians(bearing[0]) + wrap_angle(
            bearing_slot - math.radians(bearing[0]))
    top.axhline(separation_slot, color='0.3', linestyle='--', linewidth=0.8, label='slot')
    bottom.axhline(math.degrees(bearing_slot), color='0.3', linestyle='--', linewidth=0.8,
                   label='slot')
    bent = _shade_bends((top, bottom), series)
    top.set_ylabel('desired separation $L_{ijd}$ [m]')
    bottom.set_ylabel('desired bearing $\\psi_{ijd}$ [deg]')
    _at_least(top, series.desired_separation, 0.5)
    _at_least(bottom, bearing, 20.0)
    shaded = (f'\nshaded: off the slot by > {BENT_SEPARATION:g} m or '
              f'{math.degrees(BENT_BEARING):g}° (avoidance: bend and return; reshaping)'
              if bent else '')
    top.set_title(f'Desired separation and bearing of {_role(analysis, follower)}{shaded}',
                  fontsize=10)
    for ax in (top, bottom):
        ax.set_xlabel('t [s]')
        ax.grid(True, linewidth=0.4, alpha=0.5)
        handles, _ = ax.get_legend_handles_labels()
        if bent:
            handles.append(Patch(color='tab:orange', alpha=0.15, label='off the slot'))
        ax.legend(handles=handles, fontsize=8, loc='best')
    return _save(figure, path)


def desired_file(follower: str) -> str:
    """desired_<follower>.png, a '/' of a nested namespace (team/robot2) read as '_'."""
    return f'desired_{follower.replace("/", "_")}.png'


def write_figures(analysis: Analysis, follower: str | None, out: Path) -> list[Path]:
    """The figures of one bag in `out`; desired_<follower>.png when there is a follower."""
    paths = [trajectory_figure([analysis], out / 'trajectories.png')]
    if analysis.followers:
        paths += [error_figure([analysis], quantity, out / f'{quantity}_errors.png')
                  for quantity in ('separation', 'bearing')]
    if follower is not None:
        paths.append(desired_figure(analysis, follower, out / desired_file(follower)))
    return paths


def write_comparison(analyses: Sequence[Analysis], out: Path) -> list[Path]:
    """Several bags overlaid: trajectories and separation errors."""
    return [trajectory_figure(analyses, out / 'comparison_trajectories.png'),
            error_figure(analyses, 'separation', out / 'comparison_separation_errors.png')]
