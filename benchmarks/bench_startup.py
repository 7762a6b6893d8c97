"""What a training process spends before it trains: a fresh run and a resumed one, from
`train_run`'s call to its first epoch's end less the next epoch's time (a steady epoch), so
the figure means the same for code that compiled inside its first epoch as for code that
compiles before it.

    python benchmarks/bench_startup.py --env antmaze-u --seeds 2 --num-envs 4 --out rows.jsonl

No compilation cache is used (a resumed process compiles again), as in a fresh process
without one; each run directory is made afresh under a temporary folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
from beag_jax.config import get_preset  # noqa: E402
from beag_jax.run import train_run  # noqa: E402
from benchmarks.common import emit, row  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env", default="antmaze-u")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--num-envs", type=int, default=4)
    ap.add_argument("--episode-length", type=int, default=100)
    ap.add_argument("--warmup-episodes", type=int, default=8)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    env = envs.make(a.env)
    e, t = a.num_envs, a.episode_length
    cfg = dataclasses.replace(
        get_preset("paper", a.env, env), num_envs=e, episode_length=t, tau_t=t // 2,
        batch_size=64, warmup_episodes=a.warmup_episodes, episodes_per_epoch=e, eval_episodes=2,
        eval_every=2, updates_per_env_step=0.25,
        total_env_steps=(a.warmup_episodes + 4 * e) * t)  # 4 epochs: 2 fresh, 2 resumed
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = os.path.join(tmp, "run")
        for resume in (False, True):
            ends = []
            t0 = time.perf_counter()
            train_run(cfg, run_dir, seeds=list(range(a.seeds)), resume=resume, max_epochs=2,
                      checkpoint_every=1, progress=False,
                      on_epoch=lambda *_: ends.append(time.perf_counter() - t0))
            first, second = ends[0], ends[1] - ends[0]
            rows.append(row("train_startup", env=a.env, seeds=a.seeds, num_envs=e,
                            episode_length=t, warmup_episodes=a.warmup_episodes, resumed=resume,
                            to_first_epoch_end_s=round(first, 2), next_epoch_s=round(second, 2),
                            startup_s=round(first - second, 2)))
    emit(rows, a.out)


if __name__ == "__main__":
    main()
