"""One module per learner, each a ``Learner`` (algorithms/base.py) that training/runner.py drives:

    dqn.py       the DQN family: dqn, double_dqn, dueling_dqn, vdn, qmix (objectives/), model=paper | navigator
    mappo.py     MAPPO over goal actions: the team navigator (model=team loss=mappo)
    goal_dqn.py  DQN over the same goals (model=team loss=goal_dqn)
    self_improve.py  the team navigator trained on its own search's winners (model=team loss=self_improve)
    ddpg.py      DRL-EC3, centralised DDPG (recipes/ddpg_ec3_train.py, loss.name=drl_ec3)
``loss.name`` picks the learner; a loss plug-in by import path ("pkg.module:build") trains with the DQN
family's learner. A new learner is one module and one entry in ALGORITHMS (and a config group file).
"""

from __future__ import annotations

import importlib

from uav_torchrl.objectives import LOSSES

# loss.name -> "module:class" (imported when chosen, so a run loads only its own learner)
ALGORITHMS = {
    **{name: "uav_torchrl.algorithms.dqn:DQN" for name in ("dqn", "double_dqn", "dueling_dqn", "vdn", "qmix")},
    "mappo": "uav_torchrl.algorithms.mappo:MAPPO",
    "goal_dqn": "uav_torchrl.algorithms.goal_dqn:GoalDQN",
    "drl_ec3": "uav_torchrl.algorithms.ddpg:DDPG",
    "self_improve": "uav_torchrl.algorithms.self_improve:SelfImprove",
}
TEAM_LOSSES = ("mappo", "goal_dqn", "self_improve")  # the learners of model=team


def available_losses() -> list[str]:
    return sorted(set(ALGORITHMS) | set(LOSSES))


def learner_class(loss_name: str):
    """The Learner class that trains ``loss_name``; a plug-in loss ("pkg.module:build") trains with DQN's."""
    path = ALGORITHMS.get(loss_name)
    if path is None:
        if ":" not in str(loss_name):
            raise ValueError(f"loss.name={loss_name!r}: unknown; available: {', '.join(available_losses())} "
                             "or an import path pkg.module:build")
        path = ALGORITHMS["dqn"]
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)
