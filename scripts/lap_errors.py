"""Median tip error per lap (tracker and noise-free /truth) of `softbot run` logs, and optionally a
plot of them: python scripts/lap_errors.py LOG.mcap ... [--plot FILE.png]

Exp 1 logs: the mean and max of the hold's last step per repetition instead (the paper's figures).
"""

from __future__ import annotations

import sys

import numpy as np

from softbot_cli.logs.mcap import read_log
from softbot_cli.reporting.metrics import RunData, run_data


def per_lap(r: RunData, trajectory: str, quantity: str) -> tuple[float, list[float]]:
    """(median over the run, median per lap) of a trajectory's scored steps."""
    m = r.mask(trajectory)
    e, laps = r.error(quantity)[m], r.lap[m]
    return float(np.nanmedian(e)), [float(np.nanmedian(e[laps == j])) for j in np.unique(laps)]


def describe(path: str) -> list[tuple[str, str, list[float], list[float]]]:
    r = run_data(read_log(path))
    kind = (r.log.meta.get("controller") or {}).get("kind", "pi")
    rows = []
    for tr in r.trajectories():
        if r.experiment == "exp1":
            hl = r.mask(tr) & r.hold_last
            for q in ("tip", "tip_true"):
                e, reps = r.error(q)[hl], r.lap[hl]
                per = " ".join(f"{np.nanmean(e[reps == j]):.2f}" for j in np.unique(reps))
                print(
                    f"{path} {kind} points {q}: mean {np.nanmean(e):.3f} max {np.nanmax(e):.3f} | per repetition {per}"
                )
            continue
        (med, laps), (tmed, tlaps) = per_lap(r, tr, "tip"), per_lap(r, tr, "tip_true")
        print(f"{path} {kind} {tr}: median {med:.3f} (truth {tmed:.3f})")
        print("  per lap   " + " ".join(f"{v:.2f}" for v in laps))
        print("  truth     " + " ".join(f"{v:.2f}" for v in tlaps))
        rows.append((f"{kind} {tr}", r.plant, laps, tlaps))
    return rows


def plot(rows: list[tuple[str, str, list[float], list[float]]], out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (label, _, laps, tlaps) in enumerate(rows):
        x = np.arange(1, len(laps) + 1)
        (line,) = ax.plot(x, laps, "o-", label=f"{label} (tracker)", color=f"C{i}")
        ax.plot(x, tlaps, "s--", color=line.get_color(), alpha=0.6, label=f"{label} (truth)")
    ax.set_yscale("log")
    ax.set_xlabel("lap")
    ax.set_ylabel("median tip error [mm]")
    ax.set_title(f"closed loop on the {rows[0][1]} plant, per lap")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main(argv: list[str]) -> None:
    out = None
    if "--plot" in argv:
        i = argv.index("--plot")
        out, argv = argv[i + 1], argv[:i] + argv[i + 2 :]
    rows = [row for path in argv for row in describe(path)]
    if out and rows:
        plot(rows, out)


if __name__ == "__main__":
    main(sys.argv[1:])
