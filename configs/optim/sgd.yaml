# The paper's optimiser (plain SGD, lr 0.001).
name: sgd
lr: 0.001
lr_end: null             # null: constant; a number: linear decay from lr to lr_end over the run's frames
momentum: 0.0
max_grad_norm: 10.0
num_updates: 40
