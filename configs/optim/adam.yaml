name: adam
lr: 0.001                # the paper's learning rate
max_grad_norm: 10.0
num_updates: 40          # gradient steps per collected batch (UTD = num_updates / frames_per_batch)
