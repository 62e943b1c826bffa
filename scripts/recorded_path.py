"""Write experiments/recorded-path.csv: a seeded random smooth path of 60 s (x, y, z in mm, t in
s, 20 samples per second) inside the one-module robot's workspace at z = 55 ± 2 mm.

Each axis is a sum of four sines with random frequencies (0.08–0.35 Hz), phases and amplitudes
(x, y: 12 mm in all, z: 2 mm), so the path is smooth, never repeats within its minute and moves as
fast as the paper's circles (seed 0: 8.9 mm/s on average, 17.3 at most; C40 and C80 run at 9.4 and
12.6 mm/s), where a controller's lag behind the target shows. Run: python scripts/recorded_path.py [--seed 0] [--out PATH]."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

DURATION_S = 60.0
RATE_HZ = 20.0


def recorded_path(seed: int = 0) -> np.ndarray:
    """(1201, 4) rows x, y, z (mm), t (s)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(DURATION_S * RATE_HZ) + 1) / RATE_HZ
    cols = []
    for total, base in ((12.0, 0.0), (12.0, 0.0), (2.0, 55.0)):
        f = rng.uniform(0.08, 0.35, 4)
        phase = rng.uniform(0.0, 2.0 * np.pi, 4)
        amp = rng.dirichlet(np.ones(4)) * total
        cols.append(base + (amp[:, None] * np.sin(2.0 * np.pi * f[:, None] * t + phase[:, None])).sum(axis=0))
    return np.column_stack([*cols, t])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parents[1] / "experiments" / "recorded-path.csv"
    )
    args = parser.parse_args()
    rows = recorded_path(args.seed)
    header = f"# seeded random smooth path (scripts/recorded_path.py --seed {args.seed}); mm and s\nx,y,z,t\n"
    body = "\n".join(f"{x:.4f},{y:.4f},{z:.4f},{t:.2f}" for x, y, z, t in rows)
    args.out.write_text(header + body + "\n")
    print(f"{args.out}: {len(rows)} rows, {rows[-1, 3]:g} s")


if __name__ == "__main__":
    main()
