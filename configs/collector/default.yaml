# torchrl.collectors.Collector over the batched env. Frames = scenario-steps.
num_envs: 64             # B scenarios simulated at once
frames_per_batch: 1280   # 20 env steps of the 64 scenarios per collection
total_frames: 250880     # the paper's 250,000 training examples, rounded up to 196 whole batches
learning_starts: 5000    # frames collected before the first update
num_workers: 1           # >1: MultiSyncCollector, num_envs / num_workers scenarios in each worker process (1 torch thread each)
max_train_time_s: null   # wall-clock budget: stop collecting after this many seconds (then checkpoint + final evaluation)
