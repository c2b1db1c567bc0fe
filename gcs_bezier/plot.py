"""Pictures of a plan: top view, altitude, separation, clearance and speed over time.

Headless: figures are built with :class:`matplotlib.figure.Figure` on the Agg canvas, never
through ``pyplot``, so nothing is shared between calls. Everything is sampled on one vectorized
time grid, so a fleet of 50 drones plots in about a second.

The pictures are for people; certification is the checker's job (``gcs_bezier.checker``):
the curves below are sampled, the title's verdict and the closest approach come from the
checker's report when one is given.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle

from .plan import Plan, fleet_positions, min_pair_distance

if TYPE_CHECKING:
    from .checker import CheckReport
    from .mission import Geofence, Mission

__all__ = ["draw_geofence", "plot_plan", "sample_plan", "supported_formats"]

#: time samples of the curves over the whole plan
SAMPLES = 1500
#: drones up to which a legend is drawn (beyond, ids are written next to the starts only)
LEGEND_MAX = 10
#: drones up to which the ids are written next to the start markers
LABEL_MAX = 60
#: pair count per chunk when computing pairwise distances (memory cap)

_AXIS_NAMES = ("north", "east", "down")
_AXIS_COLOURS = ("tab:blue", "tab:orange", "tab:green")
_OK, _BAD, _WARN, _GREY = "#1a7f37", "#c62828", "#8e24aa", "0.45"
_FENCE = "#b8860b"  # the geofence (dark goldenrod: not a drone colour, not "bad" red)


def supported_formats() -> dict[str, str]:
    """File extensions :func:`plot_plan` can write (``{"png": "Portable Network Graphics"}``)."""
    return FigureCanvasAgg.get_supported_filetypes()


@dataclass
class Samples:
    """The plan sampled on a common grid: ``t (T,)``, ``pos`` and ``vel`` ``(D, T, d)``."""

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray


def sample_plan(plan: Plan, n: int = SAMPLES) -> Samples:
    """Positions and velocities of every drone at ``n`` instants over ``[0, plan.t_end]``."""
    t = np.linspace(0.0, plan.t_end, n)
    pos = fleet_positions(plan.trajectories, t)
    vel = np.stack([tr.velocity(t) for tr in plan.trajectories])
    return Samples(t, pos, vel)


def _obstacle_clearance(
    mission: Mission, t: np.ndarray, pos: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per instant, the smallest ``distance - radius`` over all drones and obstacles.

    Returns ``(clearance (T,), drone (T,), obstacle (T,))`` (indices of the closest pair).
    """
    dims = pos.shape[-1]
    clearance = np.full(t.shape, np.inf)
    drone = np.zeros(t.shape, dtype=int)
    obstacle = np.zeros(t.shape, dtype=int)
    for q, ob in enumerate(mission.obstacles):
        k = 2 if (ob.type == "cylinder" or dims == 2) else dims
        centre = ob.center_at(t)[:, :k]  # (T, k)
        dist = np.linalg.norm(pos[:, :, :k] - centre[None], axis=-1) - float(ob.radius)
        i = dist.argmin(axis=0)
        best = dist[i, np.arange(len(t))]
        better = best < clearance
        clearance[better] = best[better]
        drone[better], obstacle[better] = i[better], q
    return clearance, drone, obstacle


def _colours(n: int) -> list[tuple[float, float, float, float]]:
    if n <= 10:
        cmap, xs = colormaps["tab10"], np.arange(n) / 10 + 0.05
    elif n <= 20:
        cmap, xs = colormaps["tab20"], np.arange(n) / 20 + 0.025
    else:
        cmap, xs = colormaps["hsv"], np.linspace(0.0, 0.92, n)
    return [tuple(c) for c in cmap(xs)]


def _lines(ax: Axes, x: np.ndarray, y: np.ndarray, colours: list, **kw: Any) -> None:
    """One line per row of ``x`` / ``y`` ``(D, T)`` in a single collection."""
    x = np.broadcast_to(x, y.shape)
    segments = np.stack([x, y], axis=-1)
    # matplotlib's stubs want a Sequence; its docs accept a (D, T, 2) array too
    ax.add_collection(LineCollection(segments, colors=colours, **kw))  # type: ignore[arg-type]
    ax.autoscale_view()


@dataclass
class _Closest:
    """Closest approach of drone ``a`` to drone (or obstacle) ``b`` at time ``t``."""

    a: int
    b: int
    t: float
    value: float  # distance between drones, or distance - radius to an obstacle


def _closest_pair(
    plan: Plan,
    report: CheckReport | None,
    s: Samples,
    dmin: np.ndarray,
    pa: np.ndarray,
    pb: np.ndarray,
) -> _Closest | None:
    """The worst drone pair: the checker's (continuous time) if there is a report."""
    ids = [tr.id for tr in plan.trajectories]
    if report is not None:
        pairs = [p for p in report.pairs if p.kind == "drone" and p.a in ids and p.b in ids]
        if pairs:
            w = min(pairs, key=lambda p: p.min_distance)
            return _Closest(ids.index(w.a), ids.index(w.b), w.t_min, w.min_distance)
    if len(ids) < 2:
        return None
    k = int(dmin.argmin())
    return _Closest(int(pa[k]), int(pb[k]), float(s.t[k]), float(dmin[k]))


def _closest_obstacle(
    plan: Plan,
    mission: Mission,
    report: CheckReport | None,
    s: Samples,
    clear: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
) -> _Closest | None:
    """The drone and obstacle that come closest (``value`` is distance - radius)."""
    if clear is None:
        return None
    ids = [tr.id for tr in plan.trajectories]
    obs = [ob.id for ob in mission.obstacles]
    if report is not None:
        pairs = [p for p in report.pairs if p.kind == "obstacle" and p.a in ids and p.b in obs]
        if pairs:
            w = min(pairs, key=lambda p: p.margin)
            return _Closest(ids.index(w.a), obs.index(w.b), w.t_min, w.margin)
    value, drone, obstacle = clear
    k = int(value.argmin())
    return _Closest(int(drone[k]), int(obstacle[k]), float(s.t[k]), float(value[k]))


def style_top_view(ax, title: str) -> None:
    """Equal-aspect map axes, east to the right and north up (NED maps)."""
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.06)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)


def draw_geofence(ax: Axes, fence: Geofence | None) -> None:
    """The geofence box on a top view (east right, north up): a dashed rectangle, labelled."""
    if fence is None:
        return
    (n0, e0), (n1, e1) = fence.min[:2], fence.max[:2]
    ax.add_patch(
        Rectangle(
            (e0, n0), e1 - e0, n1 - n0, fill=False, ls="--", lw=1.2, ec=_FENCE, zorder=2,
            label="geofence",
        )
    )  # fmt: skip
    ax.annotate(
        "geofence", (e0, n1), xytext=(3, -10), textcoords="offset points", fontsize=7,
        color=_FENCE,
    )  # fmt: skip
    ax.update_datalim([(e0, n0), (e1, n1)])


def _top_view(
    ax: Axes,
    plan: Plan,
    mission: Mission,
    s: Samples,
    colours: list,
    closest: _Closest | None,
    closest_ob: _Closest | None,
) -> None:
    """Top view, north up: x axis east (NED y), y axis north (NED x)."""
    east, north = s.pos[:, :, 1], s.pos[:, :, 0]
    n = len(plan.trajectories)
    lw = 1.8 if n <= 10 else 1.2
    _lines(ax, east, north, colours, linewidths=lw, alpha=0.9, zorder=3)
    ax.scatter(
        east[:, 0],
        north[:, 0],
        s=36,
        c=colours,
        marker="o",
        edgecolors="k",
        linewidths=0.6,
        zorder=5,
    )
    ax.scatter(
        east[:, -1],
        north[:, -1],
        s=110,
        c=colours,
        marker="*",
        edgecolors="k",
        linewidths=0.5,
        zorder=5,
    )
    span = max(float(np.ptp(east)), float(np.ptp(north)), 1.0)

    # A faint arrow of the direction of travel, at 30 % of the time (a swap meets at 50 %).
    k = int(0.3 * (len(s.t) - 1))
    for i in range(n):
        v = s.vel[i, k, 1::-1] if s.vel.shape[-1] >= 2 else None
        speed = float(np.linalg.norm(v)) if v is not None else 0.0
        if v is None or speed < 1e-9:
            continue
        tail = np.array([east[i, k], north[i, k]])
        head = tail + v / speed * 0.04 * span
        ax.annotate(
            "",
            xy=(head[0], head[1]),
            xytext=(tail[0], tail[1]),
            zorder=4,
            arrowprops={
                "arrowstyle": "-|>",
                "color": colours[i],
                "alpha": 0.55,
                "lw": 1.0,
                "mutation_scale": 12,
            },
        )

    if n <= LABEL_MAX:
        fs = 8 if n <= 20 else 6
        for i, tr in enumerate(plan.trajectories):
            ax.annotate(
                tr.id,
                (east[i, 0], north[i, 0]),
                xytext=(4, 4),
                textcoords="offset points",
                fontsize=fs,
                color=colours[i],
                zorder=6,
            )

    draw_geofence(ax, mission.geofence)
    t_end = float(s.t[-1])
    for ob in mission.obstacles:
        c0 = ob.center_at(0.0)
        r = float(ob.radius)
        xy0 = (float(c0[1]), float(c0[0]))
        ax.add_patch(
            Circle(xy0, r, facecolor="0.55", alpha=0.25, edgecolor="0.25", lw=1.0, zorder=2)
        )
        label = ob.id if ob.type == "cylinder" or mission.dims == 2 else f"{ob.id} (sphere)"
        ax.annotate(label, xy0, ha="center", va="center", fontsize=7, color="0.2", zorder=6)
        if ob.moving:
            c1 = ob.center_at(t_end)
            xy1 = (float(c1[1]), float(c1[0]))
            ax.add_patch(Circle(xy1, r, fill=False, edgecolor="0.3", lw=1.0, ls="--", zorder=2))
            ax.annotate(
                "",
                xy=xy1,
                xytext=xy0,
                zorder=2,
                arrowprops={"arrowstyle": "->", "color": "0.3", "lw": 1.0, "ls": "--"},
            )
            ax.annotate(
                f"{ob.id} at t={t_end:.1f} s",
                (xy1[0], xy1[1] - r),
                xytext=(0, -2),
                textcoords="offset points",
                ha="center",
                va="top",
                fontsize=6,
                color="0.3",
                zorder=6,
            )

    if closest_ob is not None:  # the obstacle where it was when the drone came closest
        ob = mission.obstacles[closest_ob.b]
        c = ob.center_at(closest_ob.t)
        p = plan.trajectories[closest_ob.a].position(closest_ob.t)
        if ob.moving:
            ax.add_patch(
                Circle(
                    (float(c[1]), float(c[0])),
                    float(ob.radius),
                    fill=False,
                    edgecolor=_WARN,
                    lw=1.2,
                    ls=":",
                    zorder=2,
                )
            )
        ax.plot([p[1]], [p[0]], "x", color=_WARN, ms=8, mew=2, zorder=7)
        ax.annotate(
            f"closest to {ob.id}: {plan.trajectories[closest_ob.a].id}, "
            f"{closest_ob.value:+.3f} m\nat t = {closest_ob.t:.2f} s",
            (float(p[1]), float(p[0])),
            xytext=(0.98, 0.02),
            textcoords="axes fraction",
            ha="right",
            fontsize=8,
            color=_WARN,
            zorder=8,
            bbox={"boxstyle": "round", "fc": "white", "ec": _WARN, "alpha": 0.85},
            arrowprops={"arrowstyle": "-", "color": _WARN, "lw": 0.7, "alpha": 0.7},
        )

    if closest is not None:
        # Where every drone is at that instant: the formation around the closest pair.
        at = np.array([tr.position(closest.t) for tr in plan.trajectories])
        ax.scatter(
            at[:, 1],
            at[:, 0],
            s=30,
            c=colours,
            marker="D",
            edgecolors="k",
            linewidths=0.6,
            zorder=7,
        )
        R = float(mission.limits.safety_distance)
        pts = []
        for i in (closest.a, closest.b):
            p = plan.trajectories[i].position(closest.t)
            pts.append((float(p[1]), float(p[0])))
            ax.add_patch(Circle(pts[-1], R / 2, fill=False, edgecolor=_BAD, lw=1.4, zorder=7))
        (x0, y0), (x1, y1) = pts
        ax.plot([x0, x1], [y0, y1], color=_BAD, lw=1.0, zorder=7)
        ida, idb = plan.trajectories[closest.a].id, plan.trajectories[closest.b].id
        ax.annotate(
            f"closest pair: {ida}-{idb}, {closest.value:.3f} m\nat t = {closest.t:.2f} s "
            f"(circles: R/2 = {R / 2:g} m)",
            ((x0 + x1) / 2, (y0 + y1) / 2),
            xytext=(0.02, 0.02),
            textcoords="axes fraction",
            fontsize=8,
            color=_BAD,
            zorder=8,
            bbox={"boxstyle": "round", "fc": "white", "ec": _BAD, "alpha": 0.85},
            arrowprops={"arrowstyle": "-", "color": _BAD, "lw": 0.7, "alpha": 0.7},
        )

    style_top_view(ax, "top view (north up)")
    handles = [
        Line2D([], [], ls="", marker="o", mfc="w", mec="k", label="start"),
        Line2D([], [], ls="", marker="*", ms=10, mfc="w", mec="k", label="goal"),
    ]
    if closest is not None:
        handles.append(
            Line2D(
                [],
                [],
                ls="",
                marker="D",
                ms=5,
                mfc="w",
                mec="k",
                label=f"at t = {closest.t:.2f} s",
            )
        )
    if n <= LEGEND_MAX:
        handles = [
            Line2D([], [], color=c, lw=2, label=tr.id)
            for c, tr in zip(colours, plan.trajectories, strict=True)
        ] + handles
    ax.legend(
        handles=handles,
        fontsize=7,
        loc="upper right",
        framealpha=0.85,
        ncols=2 if len(handles) > 6 else 1,
    )


def plot_plan(
    plan: Plan, mission: Mission, path: str | os.PathLike[str], report: CheckReport | None = None
) -> None:
    """Draw ``plan`` for ``mission`` into the image file ``path`` (format from its extension).

    With ``report`` (from :func:`gcs_bezier.checker.check_plan`), the title carries its verdict
    and the closest approach is the checker's (exact, continuous time); without it the title
    says "not checked" and the closest approach is the sampled one.
    """
    s = sample_plan(plan)
    n = len(plan.trajectories)
    dims = s.pos.shape[-1]
    R = float(mission.limits.safety_distance)
    colours = _colours(n)
    dmin, pa, pb = min_pair_distance(s.pos)
    closest = _closest_pair(plan, report, s, dmin, pa, pb)
    clear = _obstacle_clearance(mission, s.t, s.pos) if mission.obstacles else None
    closest_ob = _closest_obstacle(plan, mission, report, s, clear)

    panels = (["altitude"] if dims == 3 else []) + ["separation"]
    panels += ["clearance"] if mission.obstacles else []
    panels += ["speed"]

    fig = Figure(figsize=(12, 8), dpi=110)
    FigureCanvasAgg(fig)
    heights = [0.75 if name == "altitude" else 1.0 for name in panels]
    gs = fig.add_gridspec(
        len(panels),
        2,
        width_ratios=[1.1, 1.0],
        height_ratios=heights,
        left=0.06,
        right=0.985,
        bottom=0.07,
        top=0.9,
        wspace=0.2,
        hspace=0.12,
    )
    _top_view(fig.add_subplot(gs[:, 0]), plan, mission, s, colours, closest, closest_ob)

    axes: dict[str, Axes] = {}
    first: Axes | None = None
    for row, name in enumerate(panels):
        ax = fig.add_subplot(gs[row, 1], sharex=first)
        first = first or ax
        axes[name] = ax
        ax.grid(True, alpha=0.3)
        if row < len(panels) - 1:
            ax.tick_params(labelbottom=False)
    axes[panels[-1]].set_xlabel("time [s]")

    if "altitude" in axes:
        ax = axes["altitude"]
        _lines(ax, s.t, -s.pos[:, :, 2], colours, linewidths=1.2)
        ax.set_ylabel("altitude [m]\n(-z, up)", fontsize=8)
        lo, hi = ax.get_ylim()
        if hi - lo < 2.0:  # flat fleets: do not magnify round-off into wiggles
            mid = 0.5 * (lo + hi)
            ax.set_ylim(mid - 1.0, mid + 1.0)

    ax = axes["separation"]
    if n >= 2:
        ax.plot(s.t, dmin, color="k", lw=1.3, label="min over pairs (sampled)")
        ax.set_ylim(0.0, max(float(dmin.max()), R) * 1.08)
        if closest is not None:
            ax.plot([closest.t], [closest.value], "o", color=_BAD, ms=5, zorder=5)
    else:
        ax.text(
            0.5,
            0.5,
            "one drone: no pairs",
            transform=ax.transAxes,
            ha="center",
            va="center",
            color=_GREY,
        )
        ax.set_ylim(0.0, 2 * R)
    ax.axhspan(0.0, R, color=_BAD, alpha=0.07, lw=0)
    ax.axhline(R, color=_BAD, lw=1.2, label=f"R = {R:g} m")
    ax.set_ylabel("separation [m]", fontsize=8)
    ax.legend(fontsize=7, loc="best")

    if clear is not None:
        ax = axes["clearance"]
        value = clear[0]
        ax.plot(s.t, value, color="k", lw=1.3, label="min distance - radius (sampled)")
        if closest_ob is not None:
            ax.plot([closest_ob.t], [closest_ob.value], "o", color=_WARN, ms=5, zorder=5)
        top = max(float(value.max()), 1.0) * 1.08
        bottom = min(float(value.min()), 0.0)
        ax.set_ylim(bottom - 0.05 * (top - bottom), top)
        ax.axhspan(min(bottom, 0.0) - top, 0.0, color=_BAD, alpha=0.07, lw=0)
        ax.axhline(0.0, color=_BAD, lw=1.2, label="touching")
        ax.set_ylabel("obstacle\nclearance [m]", fontsize=8)
        ax.legend(fontsize=7, loc="best")

    ax = axes["speed"]
    vmax = np.asarray(mission.limits.v_max, dtype=float)
    vabs = np.abs(s.vel).max(axis=0)  # (T, d): per axis, the fastest drone
    same = bool(np.all(vmax == vmax[0]))
    for k in range(dims):
        ax.plot(s.t, vabs[:, k], color=_AXIS_COLOURS[k], lw=1.3, label=f"|v {_AXIS_NAMES[k]}|")
        if not same:
            ax.axhline(vmax[k], color=_AXIS_COLOURS[k], lw=1.0, ls="--")
    if same:
        ax.axhline(vmax[0], color=_BAD, lw=1.2, ls="--", label=f"v_max = {vmax[0]:g} m/s")
    else:
        ax.plot([], [], color="0.3", lw=1.0, ls="--", label="v_max per axis")
    ax.set_ylim(0.0, max(float(vmax.max()), float(vabs.max())) * 1.12)
    ax.set_ylabel("max |v| over\ndrones [m/s]", fontsize=8)
    ax.legend(fontsize=7, loc="best", ncols=2)
    assert first is not None  # there is always a panel
    first.set_xlim(0.0, float(s.t[-1]) if s.t[-1] > 0 else 1.0)

    if report is None:
        status, colour = "not checked", _GREY
    elif report.ok:
        status, colour = "certified", _OK
    else:
        status, colour = "NOT certified", _BAD
    if n >= 2:
        sep = report.min_separation if report is not None else float(dmin.min())
        how = "" if report is not None else " (sampled)"
        sep_text = f"min separation {sep:.3f} m{how} (R = {R:g} m)"
    else:
        sep_text = "single drone"
    fig.suptitle(
        f"{mission.name}: {n} drone{'s' * (n != 1)}, duration {plan.t_end:.2f} s, {sep_text}",
        fontsize=12,
        x=0.06,
        ha="left",
        y=0.975,
    )
    fig.text(
        0.98, 0.975, status, color=colour, fontsize=12, fontweight="bold", ha="right", va="top"
    )
    fig.savefig(os.fspath(path))
