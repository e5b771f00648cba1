name: adam
lr: 0.001                # the paper's learning rate
lr_end: null             # null: constant; a number: linear decay from lr to lr_end over the run's frames
max_grad_norm: 10.0
num_updates: 40          # gradient steps per collected batch (UTD = num_updates / frames_per_batch)
