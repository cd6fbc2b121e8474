"""DDP under gloo on CPU with two processes: same weights on both ranks, rank 0 alone writes."""
import pytest
import torch
import torch.multiprocessing as mp

from tests.ddp import free_port, set_rank_env


def _worker(rank: int, world: int, port: int, root: str, q) -> None:
    set_rank_env(rank, world, port)
    torch.set_num_threads(1)
    from pathlib import Path

    import torch.distributed as dist

    from motionfield.config import load, to_dict
    from motionfield.estimator.train import Trainer
    from motionfield.train_utils import init_distributed
    from tests.estimator.fake import fake_samples

    d = init_distributed("cpu")
    cfg = load(["estimator.train.batch_size=4", "estimator.train.figures=0"], preset="smoke").estimator
    samples = fake_samples(24, seed=1)
    tr = Trainer(cfg, {"estimator": to_dict(cfg)}, samples[:16], samples[16:], seed=0, out_dir=Path(root) / "out",
                 resume_dir=Path(root) / "resume", resume_key="k", device=torch.device("cpu"), dist=d)
    res = tr.fit()
    w = torch.cat([p.detach().flatten() for p in tr.ema.module.parameters()])
    q.put((rank, res.steps, float(w.sum()), float(w.abs().sum()), res.final["motion_epe_mm"]))
    dist.destroy_process_group()


@pytest.mark.slow
def test_two_process_gloo_ddp(tmp_path):
    ctx = mp.get_context("spawn")
    q = ctx.SimpleQueue()
    mp.start_processes(_worker, args=(2, free_port(), str(tmp_path), q), nprocs=2, start_method="spawn")
    out = sorted(q.get() for _ in range(2))
    (_, s0, a0, b0, e0), (_, s1, a1, b1, e1) = out
    assert s0 == s1 == 4                      # 16 samples / (4 per rank x 2 ranks) = 2 steps x 2 epochs
    assert a0 == pytest.approx(a1, abs=1e-6) and b0 == pytest.approx(b1, rel=1e-7) and e0 == pytest.approx(e1)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["best.pt", "last.pt", "metrics.json"]
