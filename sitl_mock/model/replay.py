"""Replay recorded real-autopilot runs through a vehicle model and compare the figures.

Data: either the project's compact test data (``tests/data/reference/<flavor>.json``, made
by ``scripts/replay_reference.py --export``) or a full recording folder (CSV + manifest.json,
as recorded from PX4 v1.16.0 SITL (SIH) and ArduCopter 4.7-dev SITL).

Figures (the recordings' manifest ``summary``): over the window of the setpoints,
e(t) = |p_lpos(t) - p_sp(t)| with p_sp linearly interpolated at the lpos times; max and RMS;
best lag = the shift tau in [-0.5, 2.5] s (5 ms grid) minimising RMS |p_lpos(t) - p_sp(t - tau)|;
RMS and max after that shift.

Setpoints are regenerated from the run's experiment definition (min-jerk line or circle, with
the holds) at the recorded send times; type_mask 3072 -> p, v, a; 3520 -> p, v; 3576 -> p.
For PX4 the recorded velocity-estimate inconsistency (v_lpos minus the derivative of p_lpos,
0.5 s windows) is replayed as the model's estimator velocity error, since SIH's estimate
error dominates its slow runs; ``inject_bias=False`` flies the pure controller.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sitl_mock.model import make_model
from sitl_mock.model.disturbance import ReplayedEstimatorError
from sitl_mock.model.ideal import NAN, Target

DT = 0.004
FLAVORS = {"px4": "px4-v1.16-sih", "ardupilot": "arducopter-4.7-sitl"}
FIGURES = ("max_err_m", "rms_err_m", "best_lag_s", "rms_err_after_lag_m")


# -- figures -------------------------------------------------------------------------------
def _interp3(t: np.ndarray, ts: np.ndarray, ps: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t, ts, ps[:, k]) for k in range(3)], axis=1)


def tracking_figures(
    sp_t: np.ndarray, sp_p: np.ndarray, lp_t: np.ndarray, lp_p: np.ndarray
) -> dict[str, float]:
    """Max / RMS error, best lag and RMS / max after the lag (the manifest's ``summary``)."""
    w = (lp_t >= sp_t[0]) & (lp_t <= sp_t[-1])
    t = lp_t[w]
    p = lp_p[w]
    e = np.linalg.norm(p - _interp3(t, sp_t, sp_p), axis=1)
    best = (math.inf, 0.0, 0.0)
    for tau in np.round(np.arange(-0.5, 2.5 + 1e-9, 0.005), 3):
        el = np.linalg.norm(p - _interp3(t - tau, sp_t, sp_p), axis=1)
        r = float(np.sqrt(np.mean(el * el)))
        if r < best[0]:
            best = (r, float(tau), float(el.max()))
    return {
        "max_err_m": float(e.max()),
        "rms_err_m": float(np.sqrt(np.mean(e * e))),
        "best_lag_s": best[1],
        "rms_err_after_lag_m": best[0],
        "max_err_after_lag_m": best[2],
    }


# -- setpoints -----------------------------------------------------------------------------
def _min_jerk(s: float) -> tuple[float, float, float]:
    """10s^3 - 15s^4 + 6s^5 and its first two derivatives in s (s clamped to [0, 1])."""
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    return (
        10 * s**3 - 15 * s**4 + 6 * s**5,
        30 * s**2 - 60 * s**3 + 30 * s**4,
        60 * s - 180 * s**2 + 120 * s**3,
    )


def setpoint(exp: dict, t: float) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """Analytic p, v, a of the experiment at ``t`` s after the trajectory start."""
    T = float(exp["T"])
    if "R" in exp:  # circle: th' ramped 0 -> v/R (min-jerk, ramp_s), constant, back to 0
        R, v, ramp = float(exp["R"]), float(exp["v"]), float(exp["ramp_s"])
        c = exp["center"]
        w = v / R
        tt = min(max(t, 0.0), T)

        def wd(x: float) -> tuple[float, float, float]:  # th, th', th''
            if x <= ramp:
                s = x / ramp
                f, fd, _ = _min_jerk(s)
                # integral of w*f(s) dt = w*ramp*F(s), F(s) = 2.5s^4 - 3s^5 + s^6
                return w * ramp * (2.5 * s**4 - 3 * s**5 + s**6), w * f, w * fd / ramp
            return w * ramp / 2 + w * (x - ramp), w, 0.0

        if tt <= T - ramp:
            th, thd, thdd = wd(tt)
        else:
            th_end = wd(T - ramp)[0] + (w * ramp / 2)
            a, b, _ = wd(T - tt)
            th, thd, thdd = th_end - a, b, -wd(T - tt)[2]
        ct, st = math.cos(th), math.sin(th)
        p = (c[0] + R * ct, c[1] + R * st, c[2])
        vv = (-R * st * thd, R * ct * thd, 0.0)
        aa = (
            -R * ct * thd * thd - R * st * thdd,
            -R * st * thd * thd + R * ct * thdd,
            0.0,
        )
        return p, vv, aa
    p0, p1 = exp["p0"], exp["p1"]
    f, fd, fdd = _min_jerk(t / T)
    d = [p1[k] - p0[k] for k in range(3)]
    return (
        tuple(p0[k] + d[k] * f for k in range(3)),
        tuple(d[k] * fd / T for k in range(3)),
        tuple(d[k] * fdd / T**2 for k in range(3)),
    )


def target_for(exp: dict, t: float, type_mask: int) -> Target:
    """The Target the autopilot makes of the setpoint at ``t`` with ``type_mask``."""
    p, v, a = setpoint(exp, t)
    nan3 = (NAN, NAN, NAN)
    if type_mask == 3072:
        return Target(position=p, velocity=v, acceleration=a)
    if type_mask == 3520:
        return Target(position=p, velocity=v, acceleration=nan3)
    return Target(position=p, velocity=nan3, acceleration=nan3)


# -- runs ----------------------------------------------------------------------------------
@dataclass
class Run:
    """One recorded tracking run, as much as a replay needs."""

    flavor: str
    name: str
    exp: dict
    summary: dict
    sp_t: np.ndarray  # setpoint send times (vehicle clock)
    lp_t: np.ndarray  # lpos times
    lp_p: np.ndarray  # lpos positions (N x 3)
    v0: tuple[float, float, float]  # reported velocity at the first sample
    bias_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    bias_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def type_mask(self) -> int:
        return int(self.exp["type_mask"])

    def sp_positions(self) -> np.ndarray:
        t0 = float(self.exp["traj_start_t"])
        return np.array([setpoint(self.exp, t - t0)[0] for t in self.sp_t])


def _velocity_inconsistency(t: np.ndarray, p: np.ndarray, v: np.ndarray, win: float = 0.5):
    """v_lpos minus d(p_lpos)/dt over ``win`` windows, sampled every 0.1 s."""
    out_t, out_v = [], []
    h = win / 2
    for tc in np.arange(t[0] + h, t[-1] - h, 0.1):
        i0 = np.searchsorted(t, tc - h)
        i1 = np.searchsorted(t, tc + h) - 1
        if i1 - i0 < 3:
            continue
        dpdt = (p[i1] - p[i0]) / (t[i1] - t[i0])
        out_t.append(tc)
        out_v.append(v[i0 : i1 + 1].mean(axis=0) - dpdt)
    return np.array(out_t), np.array(out_v)


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    sp, lp = [], []
    with path.open() as f:
        for r in csv.DictReader(f):
            if r["kind"] == "sp":
                sp.append(float(r["t"]))
            elif r["kind"] == "lpos":
                lp.append([float(r[k]) for k in ("t", "x", "y", "z", "vx", "vy", "vz")])
    return np.array(sp), np.array(lp)


def _manifest(path: Path) -> dict[str, dict]:
    runs: dict[str, dict] = {}
    for line in path.read_text().splitlines():
        if line.strip():
            d = json.loads(line)
            runs[d["run"]] = d  # the LAST line of a run name is the valid one
    return runs


def load_recordings(folder: Path, flavor: str) -> list[Run]:
    """Every ``track_*`` run of a full recording folder (CSV + manifest.json)."""
    man = _manifest(folder / "manifest.json")
    runs = []
    for name, d in man.items():
        if not name.startswith("track_") or not (folder / f"{name}.csv").exists():
            continue
        sp_t, lp = _read_csv(folder / f"{name}.csv")
        bt, bv = _velocity_inconsistency(lp[:, 0], lp[:, 1:4], lp[:, 4:7])
        runs.append(
            Run(
                flavor,
                name,
                d["experiment"],
                d["summary"],
                sp_t,
                lp[:, 0],
                lp[:, 1:4],
                tuple(lp[0, 4:7]),
                bt,
                bv,
            )
        )
    return runs


def load_compact(path: Path, flavor: str) -> list[Run]:
    """Runs from the project's compact test data (see :func:`export_compact`)."""
    data = json.loads(path.read_text())
    runs = []
    for r in data["runs"]:
        sp_t = r["sp_t0"] + 0.02 * np.array(r["sp_k"], dtype=float) + r["sp_dt"]
        lp = np.array(r["lpos_mm"], dtype=float)
        bias = np.array(r.get("bias_mm_s", []), dtype=float).reshape(-1, 4)
        runs.append(
            Run(
                flavor,
                r["name"],
                r["experiment"],
                r["summary"],
                sp_t,
                lp[:, 0] / 1000.0 + r["lp_t0"],
                lp[:, 1:4] / 1000.0,
                tuple(r["v0"]),
                bias[:, 0] / 1000.0 + r["lp_t0"],
                bias[:, 1:4] / 1000.0,
            )
        )
    return runs


def export_compact(runs: Sequence[Run], every: int = 5) -> dict:
    """Compact, decimated form of ``runs`` (lpos every ``every``-th sample, mm / ms)."""
    out = []
    for r in runs:
        t0 = float(r.sp_t[0])
        k = np.round((r.sp_t - t0) / 0.02).astype(int)
        lp_t0 = float(r.lp_t[0])
        idx = np.arange(0, len(r.lp_t), every)
        lp = np.column_stack([np.round((r.lp_t[idx] - lp_t0) * 1000), np.round(r.lp_p[idx] * 1000)])
        item = {
            "name": r.name,
            "experiment": {k2: v for k2, v in r.exp.items() if k2 != "formula"},
            "summary": {
                k2: round(float(v), 4)
                for k2, v in r.summary.items()
                if k2 in FIGURES or k2 == "max_err_after_lag_m"
            },
            "sp_t0": t0,
            "sp_k": k.tolist(),
            "sp_dt": round(float(np.median(r.sp_t - (t0 + 0.02 * k))), 4),
            "lp_t0": lp_t0,
            "v0": [round(float(x), 3) for x in r.v0],
            "lpos_mm": lp.astype(int).tolist(),
        }
        if r.flavor == "px4" and len(r.bias_t):
            b = np.column_stack([np.round((r.bias_t - lp_t0) * 1000), np.round(r.bias_v * 1000)])
            item["bias_mm_s"] = b.astype(int).ravel().tolist()
        out.append(item)
    return {"runs": out}


# -- replay --------------------------------------------------------------------------------
def replay(run: Run, model: object | None = None, inject_bias: bool = True) -> np.ndarray:
    """Fly ``run``'s setpoints through a model; returns its reported positions at lpos times.

    The model starts at the first recorded lpos (position and velocity) in the air, gets each
    Target at its recorded send time and is stepped every 4 ms (250 Hz).
    """
    noise = None
    if inject_bias and run.flavor == "px4" and len(run.bias_t):
        noise = ReplayedEstimatorError(run.bias_t - run.lp_t[0], run.bias_v)
    m = model if model is not None else make_model(run.flavor, {}, noise=noise)
    p0 = run.lp_p[0]
    m.reset((float(p0[0]), float(p0[1]), float(p0[2])))  # type: ignore[attr-defined]
    ev = noise.vel_err if noise is not None else [0.0, 0.0, 0.0]
    for k in range(3):
        m.vel[k] = float(run.v0[k]) - ev[k]  # type: ignore[attr-defined]
    t0 = float(run.exp["traj_start_t"])
    t = float(run.lp_t[0])
    t_end = float(run.lp_t[-1])
    sp_t = run.sp_t
    n_sp = len(sp_t)
    i_sp = 0
    target = None
    ts, ps = [], []
    while t <= t_end + DT:
        while i_sp < n_sp and sp_t[i_sp] <= t:
            target = target_for(run.exp, float(sp_t[i_sp]) - t0, run.type_mask)
            i_sp += 1
        m.step(DT, target, True)  # type: ignore[attr-defined]
        t += DT
        ts.append(t)
        ps.append(m.estimate()[:3])  # type: ignore[attr-defined]
    return _interp3(run.lp_t, np.array(ts), np.array(ps))


def compare(run: Run, inject_bias: bool = True) -> tuple[dict, dict, dict]:
    """(manifest figures, figures recomputed on the stored trace, mock figures)."""
    sp_p = run.sp_positions()
    rec = tracking_figures(run.sp_t, sp_p, run.lp_t, run.lp_p)
    mock_p = replay(run, inject_bias=inject_bias)
    mock = tracking_figures(run.sp_t, sp_p, run.lp_t, mock_p)
    return run.summary, rec, mock


def within(mock: float, rec: float, rel: float = 0.2, floor: float = 0.1) -> bool:
    """|mock - rec| <= max(rel * rec, floor)."""
    return abs(mock - rec) <= max(rel * abs(rec), floor)
