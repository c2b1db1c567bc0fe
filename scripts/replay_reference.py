"""Replay recorded real-autopilot tracking runs through the mock's vehicle models.

Prints, per run, the recorded figures and the mock's (max err, RMS err, best lag, RMS after
lag).  Default data: the project's test data (tests/data/reference); ``--reference DIR``: a
full recording folder holding ``px4-v1.16-sih/`` and ``arducopter-4.7-sitl/`` (CSV +
manifest.json).  ``--plot PNG`` draws one representative run per flavor, recorded and mocked
side by side.  ``--export`` rewrites the test data from ``--reference``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sitl_mock.model.replay import (  # noqa: E402
    FLAVORS,
    Run,
    compare,
    export_compact,
    load_compact,
    load_recordings,
    replay,
    within,
)

TEST_DATA = ROOT / "tests" / "data" / "reference"
PLOT_RUNS = {"px4": "track_n10_T5_m3072", "ardupilot": "track_n10_T3.5_m3520"}


def load(flavor: str, reference: Path | None) -> list[Run]:
    """Runs of ``flavor`` from the full recordings or from the project's test data."""
    if reference is not None:
        return load_recordings(reference / FLAVORS[flavor], flavor)
    return load_compact(TEST_DATA / f"{flavor}.json", flavor)


def table(flavor: str, runs: list[Run], inject_bias: bool = True) -> list[str]:
    """Lines of the recorded-vs-mock table."""
    head = (
        f"{flavor:9s} {'run':24s} | {'max rec':>7s} {'mock':>6s} | {'rms rec':>7s} {'mock':>6s}"
        f" | {'lag rec':>7s} {'mock':>6s} | {'rms@lag rec':>11s} {'mock':>6s} | ok"
    )
    lines = [head, "-" * len(head)]
    for r in runs:
        _, rec, mock = compare(r, inject_bias=inject_bias)
        ok = (
            within(mock["max_err_m"], rec["max_err_m"])
            and within(mock["rms_err_m"], rec["rms_err_m"])
            and abs(mock["best_lag_s"] - rec["best_lag_s"]) <= 0.06
        )
        lines.append(
            f"{'':9s} {r.name:24s} | {rec['max_err_m']:7.3f} {mock['max_err_m']:6.3f}"
            f" | {rec['rms_err_m']:7.3f} {mock['rms_err_m']:6.3f}"
            f" | {rec['best_lag_s']:7.3f} {mock['best_lag_s']:6.3f}"
            f" | {rec['rms_err_after_lag_m']:11.3f} {mock['rms_err_after_lag_m']:6.3f}"
            f" | {'yes' if ok else 'NO'}"
        )
    return lines


def plot(path: Path, runs: dict[str, list[Run]]) -> None:
    """Position and error vs time of one run per flavor, recorded and mocked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(13, 8))
    for col, flavor in enumerate(("px4", "ardupilot")):
        run = next((r for r in runs.get(flavor, []) if r.name == PLOT_RUNS[flavor]), None)
        if run is None:
            continue
        t0 = float(run.exp["traj_start_t"])
        sp = run.sp_positions()
        mock = replay(run)
        i = 2 if "up" in run.exp.get("name", "") else 0
        lbl = "north" if i == 0 else "down"
        ax = axes[0, col]
        ax.plot(run.sp_t - t0, sp[:, i], "k", label="setpoint")
        ax.plot(run.lp_t - t0, run.lp_p[:, i], "r", label="recorded")
        ax.plot(run.lp_t - t0, mock[:, i], "g--", label="mock")
        ax.set_title(f"{flavor}: {run.name} ({lbl})")
        ax.set_ylabel(f"{lbl} [m]")
        ax.grid(True)
        ax.legend()
        ax = axes[1, col]
        sp_l = np.stack([np.interp(run.lp_t, run.sp_t, sp[:, k]) for k in range(3)], axis=1)
        ax.plot(run.lp_t - t0, np.linalg.norm(run.lp_p - sp_l, axis=1), "r", label="recorded")
        ax.plot(run.lp_t - t0, np.linalg.norm(mock - sp_l, axis=1), "g--", label="mock")
        ax.set_xlabel("t from trajectory start [s]")
        ax.set_ylabel("|error| [m]")
        ax.grid(True)
        ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", type=Path, help="folder of the full recordings")
    ap.add_argument("--flavor", choices=("px4", "ardupilot"), action="append")
    ap.add_argument("--plot", type=Path, help="write the recorded-vs-mock figure here")
    ap.add_argument("--no-bias", action="store_true", help="PX4: do not replay the estimate error")
    ap.add_argument("--export", action="store_true", help="rewrite tests/data/reference")
    args = ap.parse_args(argv)
    flavors = args.flavor or ["px4", "ardupilot"]
    runs = {f: load(f, args.reference) for f in flavors}
    if args.export:
        if args.reference is None:
            ap.error("--export needs --reference")
        TEST_DATA.mkdir(parents=True, exist_ok=True)
        for f, rs in runs.items():
            text = json.dumps(export_compact(rs), separators=(",", ":"))
            (TEST_DATA / f"{f}.json").write_text(text)
    for f in flavors:
        print("\n".join(table(f, runs[f], inject_bias=not args.no_bias)))
        print()
    if args.plot:
        plot(args.plot, runs)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
