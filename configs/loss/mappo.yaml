# MAPPO over goal actions (algorithms/mappo.py): ClipPPOLoss + GAE, per-UAV advantages from a centralised critic.
# Used with model=team (the team navigator); time steps are decisions (model.decision_every slots each).
name: mappo
gamma: 0.99              # per decision (20 decisions per 200-slot episode)
lmbda: 0.95              # GAE's lambda
clip_epsilon: 0.2
entropy_coef: 0.003      # the entropy bonus (the goal policy has C + 1 = 257 choices per UAV)
critic_coef: 0.5
epochs: 4                # passes over each collected batch
minibatch_size: 80       # decisions (scenario x decision, all K UAVs) per gradient step
