# A small, fast preset for the learning check and quick experiments. UAVEnvConfig field
# overrides only (consumed as `UAVEnvConfig.paper(**cfg.env)`); num_envs lives in collector/.
# K = 8 UAVs, Nt = 32 antennas, open floor plan (no inner walls), map observation,
# 10 m moves (36 km/h with the default 1 s decision interval), 100-step episodes.
num_uavs: 8
num_antennas: 32
floorplan: open
observation: map
speed_kmh: 36.0
episode_steps: 100
