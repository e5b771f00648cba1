backend: none
exp_name: ${loss.name}_${env.observation}_s${seed}
