"""Multi-process seed sweeps on JAX's distributed runtime, on CPU: local processes joined by
`jax.distributed.initialize` on localhost give the same per-seed metrics as one process, write
only their own seeds, merge at the end, and a killed sweep resumes."""

import json
import os
import socket
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from beag_jax import distributed
from tests import subprocess_xla_flags
from tests.test_train import assert_same_metrics, tiny

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_SCRIPT = r"""
import json, sys
from beag_jax import distributed
if int(sys.argv[3]) > 1:
    distributed.initialize(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), heartbeat_timeout_s=10)
import os, time
from tests.test_train import tiny
from beag_jax.run import train_run
cfg = tiny(total_env_steps=80 + int(sys.argv[5]) * 80)  # warm-up + N epochs of 80 steps
stall = os.environ.get("BEAG_TEST_STALL_AFTER_EPOCH")  # e.g. "1:1" = process 1 after epoch 1

def on_epoch(epoch, rows):
    # Hold still, checkpoint written, so the test can kill this process at a known point.
    if stall and stall == f"{sys.argv[4]}:{epoch}":
        open(os.path.join(sys.argv[1], f"stalled_{sys.argv[4]}"), "w").close()
        time.sleep(3600)

res = train_run(cfg, sys.argv[1], seeds=[0, 1, 2], progress=False,
                resume=sys.argv[6] == "1", checkpoint_every=1, on_epoch=on_epoch)
print(json.dumps(res.rows))
"""


def _port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _launch(run_dir, nproc, epochs, resume=False, port=None, stall=None):
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": subprocess_xla_flags()}
    if stall:
        env["BEAG_TEST_STALL_AFTER_EPOCH"] = stall
    addr = f"localhost:{port or _port()}"
    return [subprocess.Popen([sys.executable, "-c", _SCRIPT, str(run_dir), addr, str(nproc),
                              str(p), str(epochs), "1" if resume else "0"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                             cwd=ROOT) for p in range(nproc)]


def _rows(procs, timeout=900):
    outs = [p.communicate(timeout=timeout) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-3000:]
    return json.loads(outs[0][0].strip().splitlines()[-1])


def _same(a_rows, b_rows):
    assert [(r["epoch"], r["seed"]) for r in a_rows] == [(r["epoch"], r["seed"]) for r in b_rows]
    assert_same_metrics(a_rows, b_rows, rel=1e-4, abs=1e-5)


def test_process_seed_blocks_cover_every_seed_once():
    seeds = list(range(10))
    blocks = [distributed.process_seeds(seeds, p, 4) for p in range(4)]
    assert blocks == [[0, 1, 2], [3, 4, 5], [6, 7], [8, 9]]
    assert distributed.process_seeds([5], 0, 1) == [5]


def test_resolve_reads_flags_then_environment(monkeypatch):
    monkeypatch.setenv("JAX_COORDINATOR_ADDRESS", "host0:1234")
    monkeypatch.setenv("BEAG_NUM_PROCESSES", "4")
    monkeypatch.setenv("BEAG_PROCESS_ID", "2")
    assert distributed.resolve() == {"coordinator_address": "host0:1234", "num_processes": 4,
                                     "process_id": 2}
    assert distributed.resolve("h:1", 2, 1)["process_id"] == 1
    with pytest.raises(ValueError, match="process_id=5"):
        distributed.resolve("h:1", 2, 5)
    monkeypatch.setenv("BEAG_NUM_PROCESSES", "four")
    with pytest.raises(ValueError, match="BEAG_NUM_PROCESSES='four'"):
        distributed.resolve()
    monkeypatch.delenv("BEAG_NUM_PROCESSES")
    with pytest.raises(ValueError, match="HOST:PORT"):
        distributed.resolve("nohostport", 2, 0)


def test_two_processes_equal_one_and_resume_after_a_kill(tmp_path):
    from beag_jax.run import train_run

    # One process: this one (as _SCRIPT runs it without the distributed runtime).
    single = json.loads(json.dumps(train_run(
        tiny(total_env_steps=80 + 3 * 80), str(tmp_path / "one"), seeds=[0, 1, 2],
        progress=False, checkpoint_every=1).rows))
    # Two processes, killed: process 1 dies once it checkpointed its first epoch (it stalls
    # there, so the kill lands at a known point however fast the epochs run).
    procs = _launch(tmp_path / "two", 2, 3, stall="1:1")
    marker = tmp_path / "two" / "stalled_1"
    t0 = time.time()
    while not marker.exists() and procs[1].poll() is None and time.time() - t0 < 600:
        time.sleep(0.2)
    assert marker.exists(), procs[1].communicate()[1][-3000:]
    procs[1].kill()
    procs[0].communicate(timeout=600)  # the runtime stops it at the final barrier
    with open(tmp_path / "two" / "process_000" / "metrics.jsonl") as f:
        assert {json.loads(line)["seed"] for line in f} == {0, 1}  # only its own seeds
    assert (tmp_path / "two" / "process_001" / "checkpoints" / "1").exists()
    merged = _rows(_launch(tmp_path / "two", 2, 3, resume=True))
    _same(single, merged)
    with open(tmp_path / "two" / "run_info.json") as f:
        assert json.load(f)["num_processes"] == 2
    # The merged graph snapshots hold both processes' seeds, in seed order.
    snaps = sorted((tmp_path / "two" / "graphs").glob("epoch_*.npz"))
    assert snaps and all(np.load(f)["seeds"].tolist() == [0, 1, 2] for f in snaps)
    # The sweep's directory comes back in Python as one run, its processes' seeds joined in
    # order, and evaluates as their last epoch did.
    from beag_jax.evaluate import load_run

    two = load_run(str(tmp_path / "two"))
    assert two.seeds == [0, 1, 2] and two.epoch == 3
    again = jax.device_get(jax.jit(jax.vmap(two.trainer.evaluate))(two.state))
    last = [r for r in merged if r["epoch"] == 3]
    assert [r["seed"] for r in last] == [0, 1, 2]
    for k in ("eval/success", "eval/final_dist"):
        assert list(again[k]) == pytest.approx([r[k] for r in last], rel=1e-4, abs=1e-5), k
    # The per-process checkpoints restore without their replay buffers too, or with them.
    full = load_run(str(tmp_path / "two"), replay=True)
    assert two.state.buffer is None and full.state.buffer.num_finished.shape == (3,)
    assert (full.state.buffer.num_finished > 0).all()
    assert (full.state.graph.pos == two.state.graph.pos).all()


_TINY_CLI = ["--env", "point-maze-u", "--seeds", "2", "--max-epochs", "1",
             "--config.num-envs", "2", "--config.episode-length", "40", "--config.tau-t", "15",
             "--config.batch-size", "32", "--config.warmup-episodes", "2",
             "--config.episodes-per-epoch", "2", "--config.eval-episodes", "2",
             "--config.graph.max-nodes", "64", "--config.buffer.capacity-episodes", "16",
             "--config.agent.networks.hidden", "32", "32"]


def test_cli_refuses_bad_launch_flags_before_starting():
    for flags, match in ((["--num-processes", "2", "--process-id", "5",
                           "--coordinator-address", "localhost:1"], "process_id=5"),
                         (["--num-processes", "2", "--process-id", "0",
                           "--coordinator-address", "nohost"], "HOST:PORT"),
                         (["--distributed"], "pass --coordinator-address HOST:PORT")):
        env = {k: v for k, v in os.environ.items() if not k.startswith(("SLURM", "OMPI",
                                                                         "JAX_COORD", "BEAG_"))}
        res = subprocess.run([sys.executable, "-m", "beag_jax.cli", "train", *flags],
                             capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
        assert res.returncode != 0 and match in res.stderr + res.stdout, res.stderr[-1000:]


@pytest.mark.slow
def test_cli_two_processes_write_a_merged_run_with_plots(tmp_path):
    """The README's launch recipe on localhost: two `beag train` processes, one merged run."""
    out, addr = tmp_path / "sweep", f"localhost:{_port()}"
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": subprocess_xla_flags()}
    procs = [subprocess.Popen([sys.executable, "-m", "beag_jax.cli", "train", *_TINY_CLI,
                               "--out", str(out), "--coordinator-address", addr,
                               "--num-processes", "2", "--process-id", str(p)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=env, cwd=ROOT) for p in range(2)]
    outs = [p.communicate(timeout=900) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs[1][1][-2000:]
    assert "eval success" in outs[0][0] and "mean over 2 seeds" in outs[0][0]
    for f in ("metrics.csv", "success.png", "graph.png", "sweep.json"):
        assert (out / f).exists(), f
    with open(out / "process_001" / "metrics.jsonl") as f:
        assert {json.loads(line)["seed"] for line in f} == {1}
    ev = subprocess.run([sys.executable, "-m", "beag_jax.cli", "eval", str(out)], env=env,
                        capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert ev.returncode == 0 and "seed 0:" in ev.stdout and "seed 1:" in ev.stdout, ev.stderr
