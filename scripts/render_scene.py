"""A matplotlib render of a run log's 3D scene at one step (what Foxglove's 3D panel shows there).

python scripts/render_scene.py LOG.mcap --step K --out scene.png
"""

from __future__ import annotations

import argparse
import sys

from softbot_cli.errors import SoftbotError
from softbot_cli.reporting.scene_plot import render_scene


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", help="run log (.mcap)")
    ap.add_argument("--step", type=int, default=None, help="control step (default: the last)")
    ap.add_argument("--out", required=True, help="PNG file to write")
    args = ap.parse_args()
    try:
        print(render_scene(args.log, args.out, args.step))
    except SoftbotError as e:
        print(f"render_scene: error: {e}", file=sys.stderr)
        return e.exit_code
    return 0


if __name__ == "__main__":
    sys.exit(main())
