"""The benchmarks' tools: the launch counter (benchmarks.common.count_kernels) on hand-sized
programs, the physics breakdown's stages (bench_physics_parts) against MJX's forward, and the
end-to-end rows' script (bench_train --ablate) on a tiny config."""

import json
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp

from benchmarks.common import count_kernels


def _compiled(length):
    def f(x, w):
        def body(c, _):
            return jnp.tanh(c @ w) + 1.0, None
        return jax.lax.scan(body, x, None, length=length)[0].sum()
    return jax.jit(f).lower(jnp.ones((8, 8)), jnp.ones((8, 8))).compile().as_text()


def test_loop_bodies_count_once_per_trip():
    three, six = count_kernels(_compiled(3)), count_kernels(_compiled(6))
    per_trip = (six["total"] - three["total"]) / 3
    assert per_trip == int(per_trip) >= 2  # at least the matmul and the tanh + 1
    assert 0 < three["total"] - 3 * per_trip == six["total"] - 6 * per_trip  # the rest is fixed


def test_physics_breakdown_stages_in_turn_are_one_forward_pass():
    """bench_physics_parts times MJX's forward stage by stage: run in turn, its stages must
    give what mjx.forward gives, or the breakdown times something else."""
    import mujoco
    import numpy as np
    from mujoco import mjx

    import envs
    from benchmarks.bench_physics_parts import stages

    env = envs.make("antmaze-u")
    # A state the ant has fallen into and stands in, from C MuJoCo (no MJX step to compile).
    c = mujoco.MjData(env.mj_model)
    c.ctrl[:] = np.random.default_rng(0).uniform(-30, 30, env.mj_model.nu)
    for _ in range(40):
        mujoco.mj_step(env.mj_model, c)
    d = mjx.put_data(env.mj_model, c).replace(qacc=jnp.zeros(env.mj_model.nv))

    def in_turn(d):
        for _, fn in stages(env.mjx_model):
            d = fn(d)
        return d

    want = jax.jit(lambda x: mjx.forward(env.mjx_model, x))(d)
    got = jax.jit(in_turn)(d)
    # The ant stands on the floor: contact rows carry force, so the solver stage does work.
    assert int(np.sum(np.abs(np.asarray(want._impl.efc_force)) > 1e-3)) > 0
    for field in ("qacc", "qfrc_bias", "qacc_smooth", "xpos"):
        np.testing.assert_allclose(getattr(got, field), getattr(want, field), rtol=1e-5,
                                   atol=1e-5, err_msg=field)
    np.testing.assert_allclose(got._impl.efc_force, want._impl.efc_force, rtol=1e-5, atol=1e-5)


def test_end_to_end_row_with_its_shares(tmp_path):
    """bench_train --ablate, the script behind the GPU end-to-end rows, on a tiny point-maze
    config: the row is written before its shares, then again with them, as a time-boxed device
    call relies on."""
    out = tmp_path / "rows.jsonl"
    script = pathlib.Path(__file__).parents[1] / "benchmarks" / "bench_train.py"
    done = subprocess.run([sys.executable, str(script), "--env", "point-maze-u",
                           "--seeds", "2", "--num-envs", "2", "--episodes", "2",
                           "--episode-length", "20", "--batch", "16", "--ablate",
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    plain, shared = (json.loads(line) for line in out.read_text().splitlines())
    assert plain["env_steps_timed"] == 2 * 2 * 20  # seeds x envs x one round of episodes
    assert "share_learner" not in plain and plain["env_steps_per_s"] > 0
    assert shared["physics_rollout_steps"] == 20
    # the point maze's physics is a few flops, so its share may round to 0.0
    assert 0 <= shared["share_learner"] <= 1 and 0 <= shared["share_physics"] <= 1
    assert abs(shared["share_planner_and_rest"]) <= 1
    # the row's own fields are kept; the shares only add to them
    del plain["time"], shared["time"]
    assert plain.items() <= shared.items()

