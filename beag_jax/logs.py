"""Host-side metric files: one row per (epoch, seed) in metrics.jsonl and metrics.csv, and
seed-mean scalars as TensorBoard events."""

from __future__ import annotations

import csv
import json
import os

import numpy as np


class MetricsWriter:
    def __init__(self, run_dir: str, keep_through_epoch: int | None = None):
        self.run_dir = run_dir
        self.jsonl = os.path.join(run_dir, "metrics.jsonl")
        self.csv = os.path.join(run_dir, "metrics.csv")
        rows = read_rows(run_dir) if keep_through_epoch is not None else []
        # On resume, rows after the restored checkpoint are dropped: they will be recomputed.
        if keep_through_epoch is not None:
            rows = [r for r in rows if r["epoch"] <= keep_through_epoch]
        with open(self.jsonl, "w") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")
        self.rows = rows
        self._tb = None
        try:
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(os.path.join(run_dir, "tb"))
        except ImportError:  # TensorBoard events are optional
            pass

    def write_epoch(self, epoch: int, metrics: dict, seeds: list[int]) -> list[dict]:
        host = {k: np.asarray(v) for k, v in metrics.items()}
        new = []
        for i, seed in enumerate(seeds):
            row = {"epoch": epoch, "seed": seed}
            row.update({k: float(v[i]) for k, v in host.items()})
            new.append(row)
        with open(self.jsonl, "a") as f:
            for r in new:
                f.write(json.dumps(r) + "\n")
        self.rows.extend(new)
        self._write_csv()
        if self._tb is not None:
            step = int(np.mean(host["train/env_steps"]))
            for k, v in host.items():
                self._tb.add_scalar(k, float(np.mean(v)), step)
            self._tb.flush()
        return new

    def _write_csv(self):
        _write_csv(self.csv, self.rows)

    def close(self):
        if self._tb is not None:
            self._tb.close()


def _write_csv(path: str, rows: list[dict]) -> None:
    keys = sorted({k for r in rows for k in r}, key=lambda k: (k not in ("epoch", "seed"), k))
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def evaluated(rows: list[dict]) -> list[dict]:
    """The rows of epochs that ended with the evaluation (TrainConfig.eval_every: the others
    have no eval/* keys)."""
    return [r for r in rows if "eval/success" in r]


def last_evaluated(rows: list[dict]) -> list[dict]:
    """The rows, one per seed, of the last epoch that ended with the evaluation ([] if none)."""
    rows = evaluated(rows)
    if not rows:
        return []
    last = max(r["epoch"] for r in rows)
    return [r for r in rows if r["epoch"] == last]


def write_rows(run_dir: str, rows: list[dict]) -> None:
    """Write metrics.jsonl and metrics.csv from rows (e.g. a merged sweep), atomically."""
    tmp = os.path.join(run_dir, "metrics.jsonl.tmp")
    with open(tmp, "w") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")
    os.replace(tmp, os.path.join(run_dir, "metrics.jsonl"))
    _write_csv(os.path.join(run_dir, "metrics.csv"), rows)


def read_rows(run_dir: str) -> list[dict]:
    path = os.path.join(run_dir, "metrics.jsonl")
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def read_run_info(run_dir: str) -> dict:
    """The last finished process's run_info.json; {} if none (it was killed, or never ran)."""
    try:
        with open(os.path.join(run_dir, "run_info.json")) as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


def card(run_info: dict) -> str:
    """The machine a run's run_info names: the accelerator's kind, or "CPU (N cores)"."""
    if run_info.get("platform") != "cpu":
        return run_info.get("device", "unknown machine")
    return f"CPU ({run_info['cpu_count']} cores)" if run_info.get("cpu_count") else "CPU"


def epoch_clock(rows: list[dict], run_info: dict | None = None) -> dict[int, float]:
    """Epoch -> wall-clock seconds since the run started, from the rows' `time/wall_s`
    (summed over resumed processes, see beag_jax.run.train_run); epochs without it are left
    out. Rows of one epoch share a clock except in a multi-process run: the slowest counts.

    Rows from before that field: given its run_info.json, a run never resumed still has an
    honest clock (its init plus its epochs); a resumed one's restarted, so none ({})."""
    clock: dict[int, float] = {}
    for r in rows:
        if "time/wall_s" in r:
            clock[r["epoch"]] = max(clock.get(r["epoch"], 0.0), float(r["time/wall_s"]))
    if clock or not run_info or run_info.get("resumed") or "epoch_s" not in run_info:
        return clock
    ends = np.cumsum(run_info["epoch_s"]) + run_info["init_s_incl_compile_and_warmup"]
    return {e + 1: float(t) for e, t in enumerate(ends)}
