# python recipes/render_episode.py checkpoint=PATH out=episode.gif [still=trajectory.png] [seed=100000] [env.num_uavs=16]
# One greedy episode of a trained checkpoint, drawn as an animated GIF (matplotlib animation).
defaults:
  - _env_fields_unset@env   # every UAVEnvConfig field, unset: env.<field>=... works without +
  - _self_

checkpoint: ???       # a checkpoint.pt written by recipes/dqn_train.py (or its run folder)
checkpoints: null     # not a key of render_episode (evaluate.py's): refused with the line to write
seeds: null           # not a key of render_episode (it draws one episode: seed=S): refused
out: episode.gif
still: null           # a PNG path: also the last slot with every UAV's whole trajectory
seed: 100000          # the scenario's seed (100000.. are the held-out evaluation seeds)
env:                  # UAVEnvConfig overrides on top of the checkpoint's env config (e.g. env.floorplan=maze)
  start: above_bs     # the paper preset's take-off
search: 1             # team navigator checkpoints: candidates per decision scored by rollouts (1 = the network alone; uav_torchrl/search.py)
search_options: {temperature: 0.1, continuation: hold, replans: null, horizon: null, value: learned}   # as recipes/evaluate.py's: search_options.horizon=2 search_options.continuation=greedy cuts the rollouts after 2 decisions (the checkpoint's value of the plan)
weights: trained      # team navigator checkpoints: trained | fresh (the same network with its initial weights)
every: 2              # draw every n-th slot
fps: 15
trail: 40             # slots of trajectory drawn behind each UAV
dpi: 80

hydra:
  run:
    dir: outputs/render_episode/${now:%Y-%m-%d_%H-%M-%S}
  output_subdir: null
  job:
    chdir: false
