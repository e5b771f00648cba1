# QMixerLoss with the QMixer on the team reward.
name: qmix
gamma: 0.95
tau: 0.005
loss_function: l2
mixing_embed_dim: 32
