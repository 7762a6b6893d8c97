"""Scaling of a seed sweep over devices and processes (issue: scale-out), on one machine.

Runs the same point-maze sweep as 1 process x 1 device, 1 process x D forced host devices and
P local processes joined by `jax.distributed.initialize` on localhost, and reports steady-state
env steps/s summed over seeds (epochs after the first), the start-up cost (process start to the
end of the first epoch: imports, compilation, warm-up) and the sweep's barrier+merge overhead.

    python benchmarks/bench_scaling.py --seeds 4 --epochs 3 --out benchmarks/rows_cpu.jsonl
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import emit, row  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_WORKER = r"""
import sys, dataclasses
from beag_jax import distributed
nproc, pid = int(sys.argv[3]), int(sys.argv[4])
if nproc > 1:
    distributed.initialize(sys.argv[2], nproc, pid)
import envs
from beag_jax.config import get_preset
from beag_jax.run import train_run
env = envs.make("point-maze-u")
cfg = get_preset("paper", "point-maze-u", env)
epochs = int(sys.argv[6])
steps = cfg.warmup_steps(env) + epochs * cfg.steps_per_epoch(env)
cfg = dataclasses.replace(cfg, total_env_steps=steps)
train_run(cfg, sys.argv[1], seeds=int(sys.argv[5]), progress=False, save_checkpoints=False)
"""


def _port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def run_mode(seeds: int, epochs: int, devices: int, processes: int) -> dict:
    out = tempfile.mkdtemp(prefix="beag_scaling_")
    env = {**os.environ, "JAX_PLATFORMS": "cpu",
           "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}
    addr = f"localhost:{_port()}"
    t0 = time.time()
    procs = [subprocess.Popen([sys.executable, "-c", _WORKER, out, addr, str(processes), str(p),
                               str(seeds), str(epochs)], cwd=ROOT, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for p in range(processes)]
    for p in procs:
        _, err = p.communicate(timeout=3600)
        if p.returncode:
            raise RuntimeError(err[-2000:])
    wall = time.time() - t0
    with open(os.path.join(out, "run_info.json")) as f:
        info = json.load(f)
    per_proc = info.get("processes", [info])
    # Steady state: the processes run side by side, so their rates add up.
    rate = sum(len(i["seeds"]) * i["steps_per_epoch_per_seed"]
               / (sum(i["epoch_s"][1:]) / max(len(i["epoch_s"]) - 1, 1)) for i in per_proc)
    startup = max(i["init_s_incl_compile_and_warmup"] + i["epoch_s"][0] for i in per_proc)
    return dict(seeds=seeds, epochs=epochs, devices_per_process=devices, processes=processes,
                env_steps_per_s=round(rate, 1), startup_s=round(startup, 1),
                barrier_and_merge_s=info.get("barrier_and_merge_s", 0.0),
                wall_s=round(wall, 1))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--modes", nargs="+", default=["1x1", "1x2", "2x1"],
                    help="PROCESSESxDEVICES_PER_PROCESS")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    for mode in a.modes:
        p, d = (int(x) for x in mode.split("x"))
        fields = run_mode(a.seeds, a.epochs, d, p)
        emit([row("sweep_scaling", env="point-maze-u", **fields)], a.out)


if __name__ == "__main__":
    main()
