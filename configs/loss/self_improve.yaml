# Self-improvement (uav_torchrl/algorithms/self_improve.py): the team navigator trained on the winners of
# its own per-decision search (expert iteration). Use with model=team: model=team loss=self_improve.
name: self_improve
candidates: 16           # joint goals per decision: the greedy decoding + 15 tempered draws of the decoder
temperature: 0.1         # each UAV samples its conditional logits / temperature (0.1 = logits x 10)
continuation: hold       # rollouts keep the candidate's goals (greedy: the network decides again every decision)
replans: null            # continuation=greedy: re-decisions per rollout before the goals are kept (null: all)
horizon: null            # decisions per rollout (null: to the episode's end)
buffer_decisions: 320    # searched decisions kept (TorchRL replay buffer): 16 scenarios x 20 decisions, one batch (not saved in checkpoints: resume is exact while it holds one batch)
minibatch_size: 8        # decisions per gradient step
updates_per_batch: 8     # gradient steps per collected batch
nll_coef: 1.0            # weight of the winner's negative log-probability (per UAV)
nll_on: all              # its UAVs: all, or changed (only where the winner's goal is not the greedy candidate's)
rank_coef: 1.0           # weight of the listwise term (the winner first among the candidates)
anchor_coef: 0.0         # > 0: a trust region, the squared log-probability ratio of the candidates to the fresh decoder's
listwise: per_uav        # its softmax over the candidates' log-probabilities per UAV (per_uav) or joint (joint: sharper)
margin: 0.0              # the greedy candidate stays the target unless the best beats it by more (coverage score)
value_updates: 0         # > 0: gradient steps per batch on a value of joint plans (search.PlanValue) fitted to the rollouts' returns; 0: none
value_lr: 0.001          # its Adam learning rate
value_hidden: 64         # its hidden width
value_minibatch: 32      # sample groups per gradient step (a group: one decision's M candidates at one decision boundary of their rollouts)
value_buffer: 12000      # sample groups kept (TorchRL replay buffer; saved in checkpoints)
value_loss: centred      # centred: only the differences between a decision's candidates count (what the search's argmax reads); squared: the plain squared error
value_horizon: 2         # decisions at which train/value_regret scores the candidates (the held-out check of the value)
