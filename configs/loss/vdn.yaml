# QMixerLoss with the VDNMixer on the team reward.
name: vdn
gamma: 0.95
tau: 0.005
loss_function: l2
