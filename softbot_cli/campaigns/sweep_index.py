"""A sweep's index (campaigns/sweep.py): index.yaml and index.csv of its output folder, one entry
per run (parameters, seed, status, errors, log, spec hash), written atomically after every run; and
whether a run's log is complete (resume)."""

from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from softbot_cli.campaigns.sweep_file import Sweep
from softbot_cli.campaigns.sweep_runs import RunSpec
from softbot_cli.config import read_yaml
from softbot_cli.errors import UserError
from softbot_cli.logs.mcap import MCAP_MAGIC

STATUSES = ("ok", "failed", "interrupted", "pending")
INDEX_MAX_BYTES, INDEX_MAX_NODES = 512 * 1024 * 1024, 50_000_000  # the index of MAX_RUNS runs fits


def log_complete(path: Path) -> bool:
    """A closed MCAP log: it ends with the closing magic (written only by LogWriter.close)."""
    try:
        size = path.stat().st_size
        if size < 2 * len(MCAP_MAGIC):
            return False
        with open(path, "rb") as f:
            f.seek(size - len(MCAP_MAGIC))
            return f.read() == MCAP_MAGIC
    except OSError:
        return False


def read_index(out: Path) -> dict[str, dict[str, Any]]:
    """Run id -> entry of out/index.yaml ({} when there is none or it is unreadable)."""
    path = out / "index.yaml"
    if not path.is_file():
        return {}
    try:
        data = read_yaml(path, max_bytes=INDEX_MAX_BYTES, max_nodes=INDEX_MAX_NODES)
    except UserError:
        return {}
    runs = data.get("runs") if isinstance(data, dict) else None
    if not isinstance(runs, list):
        return {}
    return {str(r["id"]): r for r in runs if isinstance(r, dict) and "id" in r}


def load_index(folder: Path) -> dict[str, Any]:
    """out/index.yaml as written by `softbot sweep` (UserError if it is missing or damaged)."""
    path = Path(folder) / "index.yaml"
    if not path.is_file():
        raise UserError(f"{folder}: no index.yaml (not a sweep folder; run `softbot sweep SWEEP.yaml` first)")
    data = read_yaml(path, max_bytes=INDEX_MAX_BYTES, max_nodes=INDEX_MAX_NODES)
    if not isinstance(data, dict) or not isinstance(data.get("runs"), list):
        raise UserError(f"{path}: not a sweep index (no list of runs)")
    return data


def plain_data(v: Any) -> Any:
    """`v` as YAML- and JSON-safe data: numpy scalars as Python numbers, non-finite floats as None."""
    if isinstance(v, dict):
        return {str(k): plain_data(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain_data(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def pending_entry(spec: RunSpec) -> dict[str, Any]:
    return {
        "id": spec.id,
        "status": "pending",
        "params": plain_data(spec.params),
        "seed": spec.seed,
        "hash": spec.hash,
        "error": None,
        "errors": {},
        "steps": 0,
        "seconds": None,
        "log": Path(spec.log).name,
        "host": None,
        "finished": None,
    }


def entry_from(spec: RunSpec, result: dict[str, Any]) -> dict[str, Any]:
    e = pending_entry(spec)
    e.update({k: plain_data(result.get(k)) for k in ("status", "error", "errors", "steps", "seconds", "host")})
    if result.get("reach") is not None:  # base.reach: the controller model's reach (sweep_worker.reach)
        e["reach"] = plain_data(result["reach"])
    e["seconds"] = round(e["seconds"], 3) if isinstance(e["seconds"], float) else e["seconds"]
    e["finished"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    return e


def atomic_write(path: Path, data: bytes | str) -> None:
    """Write `path` through a temporary name and a rename: a reader never sees half a file."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    if isinstance(data, str):
        tmp.write_text(data)
    else:
        tmp.write_bytes(data)
    os.replace(tmp, path)


def stat_columns(entries: Sequence[dict[str, Any]]) -> list[tuple[str, str]]:
    """(trajectory, statistic) columns present in the entries' summary errors, in a stable order."""
    order = ("median_mm", "p25_mm", "p75_mm", "mean_mm", "max_mm", "n")
    trajs: list[str] = []
    stats: dict[str, set[str]] = {}
    for e in entries:
        for t, s in (e.get("errors") or {}).items():
            if t not in trajs:
                trajs.append(t)
            stats.setdefault(t, set()).update(s)
    return [(t, s) for t in trajs for s in order if s in stats[t]]


def _csv_value(v: Any) -> Any:
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return "" if v is None else v


def write_index(out: Path, sweep: Sweep, entries: Sequence[dict[str, Any]]) -> tuple[Path, Path]:
    """out/index.yaml (the sweep and every entry) and out/index.csv (one row per run)."""
    doc = {
        "sweep": sweep.describe(),
        "updated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "counts": {s: sum(e["status"] == s for e in entries) for s in STATUSES},
        "runs": list(entries),
    }
    yml, csv_path = out / "index.yaml", out / "index.csv"
    atomic_write(yml, yaml.safe_dump(plain_data(doc), sort_keys=False, default_flow_style=None, width=120))
    keys = [a.key for a in sweep.axes]
    stats = stat_columns(entries)
    reach = sorted({k for e in entries for k in e.get("reach") or {}})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [
            "id",
            "status",
            "seed",
            *keys,
            *(f"{t}.{s}" for t, s in stats),
            *(f"reach.{k}" for k in reach),
            "steps",
            "seconds",
            "error",
            "log",
            "host",
            "hash",
        ]
    )
    for e in entries:
        errs = e.get("errors") or {}
        w.writerow(
            [
                e["id"],
                e["status"],
                e["seed"],
                *(_csv_value(e["params"].get(k)) for k in keys),
                *(_csv_value(errs.get(t, {}).get(s)) for t, s in stats),
                *(_csv_value((e.get("reach") or {}).get(k)) for k in reach),
                e.get("steps", 0),
                _csv_value(e.get("seconds")),
                _csv_value(e.get("error")),
                e["log"],
                _csv_value(e.get("host")),
                e["hash"],
            ]
        )
    atomic_write(csv_path, buf.getvalue())
    return yml, csv_path
