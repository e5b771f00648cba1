# DQN over goal actions (algorithms/goal_dqn.py), the comparison to MAPPO: model=team loss=goal_dqn.
# Each UAV's Q over its goals is q_scale x the team decoding's logits given the UAVs before it;
# time steps are decisions (model.decision_every slots each), so gamma is per decision.
name: goal_dqn
gamma: 0.99              # per decision (20 decisions per 200-slot episode), as MAPPO's
tau: 0.01                # SoftUpdate rate of the target network (per gradient step)
loss_function: smooth_l1 # l2, l1, smooth_l1
q_scale: 0.01            # Q = q_scale x logits: about the least-squares fit (0.011) of the fresh decoder's logits of its goals to the per-UAV returns (paper hall)
batch_size: 32           # decisions (scenario x decision, all K UAVs) per gradient step (64 is 3x slower per decision: memory)
buffer_size: 3200        # decisions kept (the shipped budget's 32,000 frames are 3,200 decisions)
updates_per_batch: 32    # gradient steps per collected batch: 1,024 sampled decisions per 320 new (MAPPO: 4 epochs x 320)
eps_init: 0.3            # each UAV's chance, in its turn, of a uniform free legal cell instead of its best
eps_end: 0.05
annealing_fraction: 0.5  # of collector.total_frames
