"""Learner updates/s at batch 1024 for several vmapped seed counts (compile apart), the FLOPs of
one update (XLA's cost analysis), the kernels it launches (benchmarks.common.count_kernels: a
latency-bound update costs about that many launches), and the achieved FLOP/s against a
measured dense matmul.
With --torch, the same update written the released code's way in PyTorch, on the same CPU.

    python benchmarks/bench_update.py --seeds 1 8 64 --out benchmarks/rows.jsonl
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
from beag_jax.agent import AgentConfig, make_agent  # noqa: E402
from beag_jax.losses import Transition  # noqa: E402
from beag_jax.networks import NetworkConfig  # noqa: E402
from beag_jax.train import run_updates  # noqa: E402
from benchmarks.common import count_kernels, emit, row, timed  # noqa: E402


def fake_batch(key, n, env):
    k = jax.random.split(key, 4)
    obs = jax.random.normal(k[0], (n, env.observation_size))
    return Transition(obs, jax.random.uniform(k[1], (n, env.action_size), minval=-30, maxval=30),
                      obs + 0.01, jax.random.normal(k[2], (n, env.goal_size)),
                      -jnp.ones(n))


def _seconds(fn, *args) -> float:
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0


def matmul_rate(dtype=jnp.float32, sizes=(1024, 2048, 4096)) -> tuple[float, int]:
    """The best dense square matmul rate over `sizes`, and the size that gave it. One size
    is not enough: on this project's 2-core CPU a 4096^3 matmul ran at half the rate of a
    1024^3 one (cache), which put an update above "100% of the matmul rate". A GPU matmul
    takes well under a millisecond, so one call per timing mostly times its dispatch: each
    timing chains enough matmuls in one program to take about 20 ms, and the fastest of five
    timings counts (a peak is a best case)."""
    best = (0.0, 0)
    for n in sizes:
        x = (jax.random.normal(jax.random.PRNGKey(0), (n, n)) / n**0.5).astype(dtype)
        _, once, _ = timed(jax.jit(lambda a: a @ a), x, repeats=3)
        chain = max(1, min(64, int(0.02 / once)))
        # y @ a keeps y's scale (a is about orthogonal), so no chain overflows.
        fn = jax.jit(lambda a, c=chain: jax.lax.fori_loop(0, c, lambda _, y: y @ a, a))
        jax.block_until_ready(fn(x))
        fastest = min(_seconds(fn, x) for _ in range(5))
        best = max(best, (2 * n**3 * chain / fastest, n))
    return best


def torch_update_step(batch: int) -> Callable[[int], None]:
    """The released LowLearner step (critic twice, actor, polyak) with the same networks:
    `step(i)` runs the i-th update."""
    import torch
    from torch import nn

    def mlp(i, o):
        return nn.Sequential(nn.Linear(i, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(),
                             nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, o))

    obs, g, a = 29, 2, 8
    actor, c1, c2 = mlp(obs + g, a), mlp(obs + g + a, 1), mlp(obs + g + a, 1)
    ta, t1, t2 = mlp(obs + g, a), mlp(obs + g + a, 1), mlp(obs + g + a, 1)
    opt_a = torch.optim.Adam(actor.parameters(), 1e-4)
    opt_c = torch.optim.Adam(list(c1.parameters()) + list(c2.parameters()), 1e-3)
    o, o2 = torch.randn(batch, obs), torch.randn(batch, obs)
    gg, aa, r = torch.randn(batch, g), torch.rand(batch, a) * 60 - 30, -torch.ones(batch, 1)

    def q(c, o, g, a):
        d = c(torch.cat([o, g, a / 30], -1))
        return -(1 - torch.exp(d * torch.log(torch.tensor(0.99)))) / 0.01

    def step(i):
        for _ in (c1, c2):  # released: critic_loss is computed once per critic
            with torch.no_grad():
                na = 30 * torch.tanh(ta(torch.cat([o2, gg], -1)))
                na = na + 0.05 * torch.randn_like(na)
                y = (r + 0.99 * torch.min(q(t1, o2, gg, na), q(t2, o2, gg, na))).clamp(-80, 0)
            loss = ((q(c1, o, gg, aa) - y) ** 2).mean() + ((q(c2, o, gg, aa) - y) ** 2).mean()
            opt_c.zero_grad()
            loss.backward()
            opt_c.step()
        if i % 2 == 0:
            pa = 30 * torch.tanh(actor(torch.cat([o, gg], -1)))
            al = -q(c1, o, gg, pa).mean() + 0.01 * ((pa / 30) ** 2).mean()
            opt_a.zero_grad()
            al.backward()
            opt_a.step()
        if i % 10 == 0:
            with torch.no_grad():
                for t, s in ((ta, actor), (t1, c1), (t2, c2)):
                    for pt, ps in zip(t.parameters(), s.parameters(), strict=True):
                        pt.mul_(0.995).add_(0.005 * ps)

    step(0)
    return step


def alternating_rates(jax_call, torch_step, jax_updates: int, torch_updates: int = 20,
                      blocks: int = 5) -> tuple[float, float]:
    """Median updates/s of JAX and PyTorch timed in alternating blocks, so that both see the
    same machine: this CPU's speed drifts by up to 2x between minutes."""
    jax_rates, torch_rates = [], []
    for _ in range(blocks):
        t0 = time.perf_counter()
        jax.block_until_ready(jax_call())
        jax_rates.append(jax_updates / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        for i in range(torch_updates):
            torch_step(i)
        torch_rates.append(torch_updates / (time.perf_counter() - t0))
    return float(np.median(jax_rates)), float(np.median(torch_rates))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 8])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--inner", type=int, default=20, help="updates per timed call (scan)")
    ap.add_argument("--torch", action="store_true")
    ap.add_argument("--precision", default="default", choices=["default", "highest"])
    ap.add_argument("--dtype", default="float32", choices=["float32", "bfloat16"],
                    help="networks.compute_dtype (the matmul rate is measured in the same dtype)")
    ap.add_argument("--schedule", default="static", choices=["static", "traced"],
                    help="TD3's delays laid out at trace time with one guard per call "
                         "(train.run_updates, what training runs) or plain traced TD3 steps "
                         "with a guard each")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    if a.torch and 1 not in a.seeds:
        ap.error(f"--torch compares with the 1-seed JAX update; --seeds {a.seeds} has no 1")
    every, target_every = AgentConfig().actor_update_every, AgentConfig().target_update_every
    if a.inner % target_every:
        ap.error(f"--inner {a.inner}: must be a multiple of target_update_every "
                 f"({target_every}) for the static schedule")
    env = envs.make("antmaze-u")
    net = dataclasses.replace(NetworkConfig(), compute_dtype=a.dtype)
    agent = make_agent(AgentConfig(networks=net), env)
    rows, one_seed_call = [], None
    with jax.default_matmul_precision(a.precision if a.precision != "default" else None):
        for s in a.seeds:
            keys = jax.random.split(jax.random.key(0), s)
            states = jax.vmap(agent.init)(keys)
            batches = jax.vmap(lambda k: fake_batch(k, a.batch, env))(keys)

            def many(st, b, k):
                """`inner` updates on one batch: as train.py runs them (run_updates: static
                TD3 delays, one guard) or plain traced TD3 steps, each guarded."""
                if a.schedule == "static":
                    return run_updates(agent, st, lambda _: b, k, a.inner, every,
                                       target_every)[0]
                return jax.lax.scan(lambda s_, kk: (agent.update(s_, b, kk)[0], None), st,
                                    jax.random.split(k, a.inner))[0]

            fn = jax.jit(jax.vmap(many))
            first, run, _ = timed(fn, states, batches, keys, repeats=3)
            # The reference right after the update, in the same minute of a drifting CPU.
            peak, peak_n = matmul_rate(jnp.dtype(a.dtype))
            if s == 1:
                one_seed_call = lambda fn=fn, args=(states, batches, keys): fn(*args)  # noqa: E731
            compiled = fn.lower(states, batches, keys).compile()  # for its launch count
            # XLA's cost analysis counts a loop body once: the FLOPs of one update from
            # programs of one step with and without the (delayed) actor pass.
            def step_flops(with_actor):
                c = jax.jit(jax.vmap(lambda st_, b_, k_: agent.update(
                    st_, b_, k_, with_actor, False)[0])).lower(states, batches, keys).compile()
                c = c.cost_analysis()
                return float((c[0] if isinstance(c, list) else c).get("flops", float("nan")))

            if a.schedule == "static":
                flops = (step_flops(True) + (every - 1) * step_flops(False)) / every / s
            else:  # the traced rule computes the actor's pass every update
                flops = step_flops(True) / s
            launches = count_kernels(compiled.as_text())
            ups = a.inner / run
            rows.append(row("agent_update", seeds=s, batch=a.batch, precision=a.precision,
                            dtype=a.dtype, schedule=a.schedule,
                            jit_s=round(first - run, 2), updates_per_s=round(ups, 1),
                            seed_updates_per_s=round(ups * s, 1),
                            flops_per_update=flops,
                            kernels_per_update=round(launches["total"] / a.inner, 1),
                            kernel_ops={k: round(v / a.inner, 1) for k, v in launches.items()
                                        if k != "total"},
                            achieved_tflops=round(flops * s * ups / 1e12, 3),
                            matmul_tflops_f32=round(peak / 1e12, 2), matmul_n=peak_n,
                            fraction_of_matmul=round(flops * s * ups / peak, 3)))
            emit(rows[-1:], a.out)
    if a.torch:
        import torch

        jax_1, r = alternating_rates(one_seed_call, torch_update_step(a.batch), a.inner)
        rows.append(row("agent_update_torch_released", seeds=1, batch=a.batch,
                        torch=torch.__version__, threads=torch.get_num_threads(),
                        timing="blocks", updates_per_s=round(r, 2),
                        jax_updates_per_s_same_window=round(jax_1, 1),
                        jax_over_torch=round(jax_1 / r, 2)))
        emit(rows[-1:], a.out)


if __name__ == "__main__":
    main()
