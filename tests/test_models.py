"""The paper's Q-network: layer shapes and parameter count computed by hand from section III-A."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from uav_torchrl.models import PaperQNet


def _hand_count(num_outputs: int) -> int:
    """The paper's network on a 4 x 32 x 32 input, weights + biases, layer by layer."""
    conv1 = 4 * 8 * 4 * 4 + 8  # 8 filters 4x4 over 4 channels: 520
    conv2 = 8 * 16 * 2 * 2 + 16  # 16 filters 2x2 over 8 channels: 528
    conv3 = 16 * 16 * 3 * 3 + 16  # 16 filters 3x3 over 16 channels: 2320
    # spatial: (32 - 4) // 2 + 1 = 15, (15 - 2) // 2 + 1 = 7, 7 - 3 + 1 = 5 -> 16 * 5 * 5 = 400
    fc = 400 * 256 + 256  # 102,656
    out = 256 * num_outputs + num_outputs
    return conv1 + conv2 + conv3 + fc + out


def test_paper_parameter_count_rss():
    net = PaperQNet(num_uavs=32, num_actions=5, obs_size=32, observation="rss")
    assert sum(p.numel() for p in net.parameters()) == _hand_count(32 * 5) == 147_144


def test_paper_layer_shapes():
    net = PaperQNet(num_uavs=32, num_actions=5, obs_size=32, observation="rss")
    shapes = []
    for m in net.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            m.register_forward_hook(lambda mod, i, o: shapes.append(tuple(o.shape[1:])))
    q = net(torch.rand(3, 4, 32, 32))
    assert shapes == [(8, 15, 15), (16, 7, 7), (16, 5, 5), (256,), (160,)]
    assert q.shape == (3, 32, 5)
    convs = [m for m in net.modules() if isinstance(m, nn.Conv2d)]
    assert [(c.kernel_size, c.stride) for c in convs] == [((4, 4), (2, 2)), ((2, 2), (2, 2)), ((3, 3), (1, 1))]


def test_map_head_tells_uavs_apart():
    torch.manual_seed(0)
    net = PaperQNet(num_uavs=6, num_actions=5, obs_size=32, observation="map")
    # torso unchanged, the head reads 256 torso features + 4 per-UAV inputs + a one-hot UAV index
    assert net.head[0].in_features == 256 + 4 + 6
    obs = torch.rand(2, 4, 32, 32)
    agents = torch.rand(2, 6, 4)
    agents[:, 1] = agents[:, 0]  # UAVs 0 and 1 see identical inputs: only their index differs
    q = net(obs, agents)
    assert q.shape == (2, 6, 5)
    assert not torch.allclose(q[:, 0], q[:, 1])
    # the same UAV with the same inputs gets the same Q-values whatever the others see
    agents2 = agents.clone()
    agents2[:, 2:] = torch.rand(2, 4, 4)
    torch.testing.assert_close(net(obs, agents2)[:, :2], q[:, :2])
    # extra leading dims are kept
    assert net(obs.expand(3, 2, 4, 32, 32), agents.expand(3, 2, 6, 4)).shape == (3, 2, 6, 5)
    with pytest.raises(ValueError, match="agent_obs"):
        net(obs)


@pytest.mark.parametrize("observation", ["rss", "map"])
def test_dueling_mean_over_actions_is_the_value_stream(observation):
    torch.manual_seed(1)
    net = PaperQNet(num_uavs=32, num_actions=5, obs_size=32, observation=observation, dueling=True)
    obs, agents = torch.rand(4, 4, 32, 32), torch.rand(4, 32, 4)
    q = net(obs, agents) if observation == "map" else net(obs)
    feats = net.torso(obs)
    if observation == "rss":
        value = net.head.value(feats)  # [4, K]
    else:
        ids = torch.eye(32).expand(4, 32, 32)
        hidden = net.head[1](net.head[0](torch.cat([feats[:, None].expand(-1, 32, -1), agents, ids], -1)))
        value = net.head[2].value(hidden)[..., 0]
    # Q = V + A - mean_a A  =>  mean_a Q = V
    torch.testing.assert_close(q.mean(-1), value, rtol=1e-5, atol=1e-5)


def test_small_rss_input_is_padded():
    net = PaperQNet(num_uavs=8, num_actions=5, obs_size=8, observation="rss")
    assert net(torch.rand(2, 4, 8, 8)).shape == (2, 8, 5)
    # padded to 14 x 14: (14-4)//2+1 = 6, (6-2)//2+1 = 3, 3-3+1 = 1 -> 16 features before the FC layer
    assert net.torso.fc[1].in_features == 16
