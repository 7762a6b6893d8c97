"""Hyperparameter sweeps (e.g. the paper's Figure 8 ablations: delta0 x tau_n x seeds).

A grid such as `graph.delta0=2,4,8 tau_n=1,3,5` is split by what each field does to the
program:

- traced fields (`beag_jax.train.TRACED_FIELDS`: tau_n, tau_t, reach_radius) are read from the
  training state, so every value of them runs inside ONE compiled program: its rows are
  (traced combination x seed), vmapped and sharded like seeds;
- every other field (delta0, capacities, network sizes, num_envs, learning rates, presets'
  switches, ...) fixes shapes or code, so each of its combinations is its own run directory
  under OUT/, compiled once.

Every row of every run keeps its seed's key, so combination c with seed i sees the same
environment and network initialisation as any other combination with seed i (common random
numbers across the ablation). `summary.csv` holds, per combination, the final evaluation and
the sample-efficiency / wall-clock trade-off: how many seeds reached `SUCCESS_THRESHOLD` and,
over those seeds, the (lower) median env steps and wall-clock seconds (from the run's start,
compilation included) to get there.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import os

import numpy as np

from beag_jax.config import TrainConfig
from beag_jax.logs import epoch_clock, evaluated, read_rows, read_run_info
from beag_jax.train import TRACED_FIELDS

SUCCESS_THRESHOLD = 0.9
"""Evaluation success that counts as solved in summary.csv (the issue's AntMaze-U target)."""


def parse_grid(specs: list[str]) -> dict[str, list[str]]:
    """`["graph.delta0=2,4,8", "tau_n=1,3"]` -> {"graph.delta0": ["2", "4", "8"], ...}."""
    grid = {}
    for spec in specs:
        name, sep, values = spec.partition("=")
        if not sep or not name or not values:
            raise ValueError(f"--grid {spec!r}; expected FIELD=V1,V2,... (e.g. tau_n=1,3,5)")
        if name in grid:
            raise ValueError(f"--grid {name!r} given twice")
        grid[name] = [v for v in values.split(",") if v]
    return grid


def _field(cfg, path: str):
    obj = cfg
    for part in path.split("."):
        if not dataclasses.is_dataclass(obj) or part not in {f.name for f in
                                                              dataclasses.fields(obj)}:
            raise ValueError(f"--grid field {path!r} is not a TrainConfig field")
        obj = getattr(obj, part)
    return obj


def _convert(cfg: TrainConfig, path: str, text: str):
    current = _field(cfg, path)
    try:
        if isinstance(current, bool):
            if text.lower() not in ("true", "false"):
                raise ValueError
            return text.lower() == "true"
        if isinstance(current, int):
            return int(text)
        if isinstance(current, float) or current is None:
            return float(text)
        if isinstance(current, str):
            return text
    except ValueError:
        pass
    raise ValueError(f"--grid {path}={text!r}: cannot be read as the field's type "
                     f"({type(current).__name__})")


def replace_path(cfg, path: str, value):
    """dataclasses.replace along a dotted path (`graph.delta0`)."""
    head, _, rest = path.partition(".")
    if not rest:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: replace_path(getattr(cfg, head), rest, value)})


def plan(cfg: TrainConfig, grid: dict[str, list[str]], seeds: list[int]):
    """[(name, static config, seeds per row, traced hparams per row, combos)] for the grid."""
    if "env" in grid:  # each env has its own preset defaults (budgets, grid, tau_t)
        raise ValueError("--grid env=...: sweep one environment per `beag sweep` (--env picks "
                         "its preset's defaults); run one sweep per environment")
    values = {k: [_convert(cfg, k, v) for v in vs] for k, vs in grid.items()}
    traced = {k: v for k, v in values.items() if k in TRACED_FIELDS}
    static = {k: v for k, v in values.items() if k not in TRACED_FIELDS}
    traced_combos = [dict(zip(traced, c, strict=True))
                     for c in itertools.product(*traced.values())]
    runs = []
    for combo in itertools.product(*static.values()):
        fixed = dict(zip(static, combo, strict=True))
        run_cfg = cfg
        for k, v in fixed.items():
            run_cfg = replace_path(run_cfg, k, v)
        name = ",".join(f"{k}={v}" for k, v in fixed.items()) or "base"
        row_seeds = [s for _ in traced_combos for s in seeds]
        hparams = {k: [c[k] for c in traced_combos for _ in seeds] for k in traced}
        runs.append((name, run_cfg, row_seeds, hparams, fixed))
    return runs


def run_sweep(cfg: TrainConfig, out: str, grid: dict[str, list[str]], seeds: list[int],
              **train_kw) -> str:
    """Train every combination of `grid` x `seeds` under `out`; returns summary.csv's path, or
    None when a stop from outside (`stop_requested`, see `train_run`) ended a run early: that
    run is checkpointed and the runs after it are not started. Called again with the same
    arguments, it goes on from there (`sweep_run_state`)."""
    from beag_jax.run import check_run_dir, train_run

    runs = plan(cfg, grid, seeds)
    check_run_dir(out)
    # refuse any bad combination, or a run directory of another run, before training any
    where = {}
    for name, run_cfg, row_seeds, hparams, _ in runs:
        run_cfg.validate(_env(run_cfg))
        where[name] = sweep_run_state(os.path.join(out, name), run_cfg, row_seeds, hparams,
                                      train_kw.get("base_seed", 0))
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "sweep_grid.json"), "w") as f:
        json.dump({"grid": grid, "seeds": seeds, "traced": [k for k in grid if k in
                                                            TRACED_FIELDS]}, f, indent=2)
    summary = []
    for name, run_cfg, row_seeds, hparams, fixed in runs:
        run_dir = os.path.join(out, name)
        if where[name] != "finished":
            res = train_run(run_cfg, run_dir, row_seeds, hparams=hparams,
                            resume=where[name] == "stopped", **train_kw)
            if res.interrupted:
                return None
        summary += summarise_run(run_dir, fixed, list(hparams))
    path = os.path.join(out, "summary.csv")
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(summary[0]))
        w.writeheader()
        w.writerows(summary)
    return path


ABSENT = "<absent>"


def changed_fields(there: dict, here: dict) -> dict[str, tuple]:
    """Two config.json-style dicts as dotted fields: {field: (there, here)} for each field
    whose values differ, sorted, ABSENT where one of them lacks it."""
    from flax.traverse_util import flatten_dict

    a, b = flatten_dict(there, sep="."), flatten_dict(here, sep=".")
    pairs = {k: (a.get(k, ABSENT), b.get(k, ABSENT)) for k in sorted(set(a) | set(b))}
    return {k: v for k, v in pairs.items() if v[0] != v[1]}


def config_differences(there: dict, here: dict, most: int = 4) -> str:
    """The config.json fields (dotted) whose values differ, as "field there -> here", at most
    `most` of them: what a refusal should name (e.g. a default changed since the run)."""
    changed = changed_fields(there, here)
    said = ", ".join(f"{k} {a!r} -> {b!r}" for k, (a, b) in list(changed.items())[:most])
    return said + (f" and {len(changed) - most} more" if len(changed) > most else "")


def sweep_run_state(run_dir: str, cfg: TrainConfig, seeds: list[int], hparams: dict,
                    base_seed: int) -> str:
    """Where a sweep's run stands, so that the same `beag sweep` again goes on where it
    stopped: "new" (no run in `run_dir`), "stopped" (this very run, stopped before its last
    epoch: resumed) or "finished" (its rows reach the last epoch: read, not trained again).
    A run there of another config, seeds, traced values or base seed is refused."""
    from beag_jax.run import config_to_dict, run_files_in

    if not run_files_in(run_dir):
        return "new"
    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            meta = json.load(f)
    except (OSError, ValueError):
        meta = None
    want = {"config": config_to_dict(cfg), "seeds": seeds, "hparams": hparams,
            "base_seed": base_seed}
    want = json.loads(json.dumps(want))  # tuples as config.json has them, lists
    differs = [k for k in want if meta is None or meta.get(k) != want[k]]
    if differs:
        if meta is None:
            why = ": no readable config.json"
        elif "config" in differs:
            why = "; config: " + config_differences(meta.get("config") or {}, want["config"])
        else:
            why = ""
        raise ValueError(
            f"{run_dir!r} holds a run, but not this sweep's ({', '.join(differs)} differ{why}):"
            " give the sweep another --out, or remove that directory"
        )
    done = max((r["epoch"] for r in read_rows(run_dir)), default=0)
    return "finished" if done >= meta["num_epochs"] else "stopped"


def _env(cfg):
    from beag_jax.run import make_env

    return make_env(cfg)


def summarise_run(run_dir: str, fixed: dict, traced: list[str] = ()) -> list[dict]:
    """summary.csv's rows for one finished run directory: one per traced combination."""
    rows = read_rows(run_dir)
    return _summarise(rows, fixed, list(traced), epoch_clock(rows, read_run_info(run_dir)))


def _first_epoch_at(rows: list[dict], threshold: float) -> int | None:
    for r in sorted(evaluated(rows), key=lambda r: r["epoch"]):
        if r["eval/success"] >= threshold:
            return r["epoch"]
    return None


def _summarise(rows: list[dict], fixed: dict, traced: list[str],
               clock: dict[int, float]) -> list[dict]:
    # The last epoch that evaluated (the run's last unless it was stopped); with none (a run
    # stopped before its first evaluation, eval_every > 1) the last epoch, its success NaN.
    last = max(r["epoch"] for r in (evaluated(rows) or rows))
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        # Metrics store every traced value as a float; 3.0 reads back as the tau_n it was.
        key = tuple(int(v) if float(v).is_integer() else v for v in (r[f"hp/{k}"] for k in traced))
        groups.setdefault(key, []).append(r)
    out = []
    for key, rs in groups.items():
        final = [r for r in rs if r["epoch"] == last]
        succ = np.array([r.get("eval/success", np.nan) for r in final])
        steps_of = {r["epoch"]: r["train/env_steps"] for r in rs}
        hit = [e for e in (_first_epoch_at([r for r in rs if r["seed"] == s], SUCCESS_THRESHOLD)
                           for s in sorted({r["seed"] for r in rs})) if e is not None]
        med = sorted(hit)[(len(hit) - 1) // 2] if hit else None  # lower median if even
        out.append({**fixed, **dict(zip(traced, key, strict=True)), "seeds": len(final),
                    "epoch": last, "env_steps": final[0]["train/env_steps"],
                    "eval_success_mean": float(succ.mean()),
                    "eval_success_std": float(succ.std()),
                    "graph_nodes_mean": float(np.mean([r["graph/nodes"] for r in final])),
                    "seeds_reaching": len(hit),
                    "env_steps_to_threshold_median": steps_of[med] if hit else "",
                    "wall_s_to_threshold_median": clock.get(med, "") if hit else ""})
    return out


__all__ = ["parse_grid", "plan", "replace_path", "run_sweep", "summarise_run"]
