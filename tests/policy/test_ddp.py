"""Policy training under DDP (gloo on CPU, two processes): both ranks end with the same EMA weights, for both
outputs (the rigid output without a residual must leave no parameter without a gradient)."""
import pytest
import torch
import torch.multiprocessing as mp

from tests.ddp import free_port, set_rank_env


def _worker(rank: int, world: int, port: int, output: str, q) -> None:
    set_rank_env(rank, world, port)
    torch.set_num_threads(1)
    from dataclasses import replace

    import numpy as np
    import torch.distributed as dist

    from motionfield.config import load
    from motionfield.policy.data import FrameBatcher, Normalizer, build_frameset
    from motionfield.policy.model import PolicyModel
    from motionfield.policy.train import train_policy
    from motionfield.train_utils import init_distributed
    from tests.policy import fake

    d = init_distributed("cpu")
    pcfg = load(preset="smoke").policy
    pcfg = replace(pcfg, head="gaussian", output=output, optim=replace(pcfg.optim, steps=3, batch_size=2))
    fs = build_frameset([fake.make_video(f"ep{i}", i, frames=4) for i in range(2)], pcfg)
    norm = Normalizer.fit(fs, pcfg.norm)
    torch.manual_seed(0)
    model = PolicyModel(pcfg, norm)
    out = train_policy(model, FrameBatcher(fs, pcfg.intrinsics_map, norm.f_ref), None, np.arange(0), pcfg, 0, d,
                       None)
    w = torch.cat([p.detach().flatten() for p in out.ema.module.parameters()])
    q.put((rank, out.steps, float(w.sum()), float(w.abs().sum())))
    dist.destroy_process_group()


@pytest.mark.slow
@pytest.mark.parametrize("output", ["field", "rigid"])
def test_two_process_gloo_ddp(output):
    ctx = mp.get_context("spawn")
    q = ctx.SimpleQueue()
    mp.start_processes(_worker, args=(2, free_port(), output, q), nprocs=2, start_method="spawn")
    (_, s0, a0, b0), (_, s1, a1, b1) = sorted(q.get() for _ in range(2))
    assert s0 == s1 == 3
    assert a0 == pytest.approx(a1, abs=1e-6) and b0 == pytest.approx(b1, rel=1e-7)
