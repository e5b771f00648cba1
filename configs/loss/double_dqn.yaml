name: double_dqn
gamma: 0.95              # discount (the paper does not state it)
tau: 0.005               # SoftUpdate rate of the target network
loss_function: l2        # l2, l1, smooth_l1
