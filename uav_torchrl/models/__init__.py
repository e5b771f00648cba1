"""Q-networks, one module per family (chosen by the ``model`` config group):

- ``paper``: the paper's convolutional Q-network on the scenario observation (models/paper.py);
- ``navigator``: one network shared by all UAVs over each UAV's egocentric views (models/navigator.py);
- a plug-in, without editing the package: ``model.name=my_pkg.my_mod:build`` (an import path), where
  ``build(env_config, observation_spec, model_cfg: dict) -> torch.nn.Module`` returns a module with an
  ``in_keys`` attribute (the env keys its forward reads, in order, e.g. ``[("agents", "observation")]``)
  whose forward returns Q-values [*, K, num_actions]; ``+model.<key>=...`` entries reach ``model_cfg``.
"""

from uav_torchrl.models.navigator import NavigatorQNet
from uav_torchrl.models.paper import TORSO_FEATURES, PaperQNet, PaperTorso, conv_out_size

__all__ = ["PaperTorso", "PaperQNet", "conv_out_size", "TORSO_FEATURES", "NavigatorQNet"]
