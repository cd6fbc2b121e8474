import pytest
import torch

from motionfield.estimator.config import UNetConfig
from motionfield.estimator.unet import UNet, num_parameters


@pytest.mark.parametrize("sep", [0, 1, 2, 3])
def test_heads_shapes_and_split(sep):
    cfg = UNetConfig(base_channels=8, channel_mults=[1, 2, 4, 8], separate_up_blocks=sep)
    net = UNet(5, {"depth": 1, "motion": 3}, cfg)
    out = net(torch.randn(2, 5, 16, 24))
    assert out["depth"].shape == (2, 1, 16, 24) and out["motion"].shape == (2, 3, 16, 24)
    assert len(net.shared_up) == 3 - sep and all(len(v) == sep for v in net.head_up.values())


def test_heads_are_independent_below_the_split():
    cfg = UNetConfig(base_channels=8, channel_mults=[1, 2, 4], separate_up_blocks=2)
    net = UNet(3, {"a": 1, "b": 1}, cfg)
    out = net(torch.randn(1, 3, 16, 16))
    out["a"].sum().backward()
    assert all(p.grad is None for p in net.head_up["b"].parameters())
    assert all(p.grad is not None for p in net.head_up["a"].parameters())


def test_time_embedding_conditions_the_output():
    cfg = UNetConfig(base_channels=8, channel_mults=[1, 2, 4])
    net = UNet(2, {"eps": 2}, cfg, time_embedding=True)
    x = torch.randn(2, 2, 16, 16)
    a = net(x, torch.tensor([0, 0]))["eps"]
    b = net(x, torch.tensor([0, 70]))["eps"]
    assert torch.allclose(a[0], b[0]) and not torch.allclose(a[1], b[1])
    with pytest.raises(ValueError, match="time embedding"):
        net(x)


def test_input_must_be_padded_and_tiny_size():
    cfg = UNetConfig()
    net = UNet(10, {"depth": 1, "motion": 3}, cfg)
    with pytest.raises(ValueError, match="multiple of 16"):
        net(torch.randn(1, 10, 30, 32))
    assert 1.8e6 < num_parameters(net) < 2.3e6        # the tiny preset's ~2M at 16 base channels
    assert [m.conv1.out_channels for m in net.down] == [16, 32, 64, 128, 256]
    assert net.down[0].norm1.num_groups == 2            # 8 channels per group
